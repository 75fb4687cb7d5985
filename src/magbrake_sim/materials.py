"""Saturating B-H curves: monotone C1 interpolation, extension beyond the table, energy
densities.

One implementation serves the magnetic-circuit model (compiled kernels over pads) and the FEM
engine (vectorised over quadrature points): both call :func:`bh_eval` through
:class:`BHCurve`. The curve is stored as H(B) on the data's B nodes with monotone (Fritsch-
Carlson / PCHIP) slopes; past its last node it continues with slope dB/dH = μ0, and it is odd
in B.

Beyond the table (``extension``):

- ``"mu0"`` (the default): B = B_n + μ0 (H − H_n) from the last point (H_n, B_n), i.e.
  B = μ0 H + J_n with the polarization J_n = B_n − μ0 H_n of the last point held. It needs
  nothing the table does not give, and a table that reaches saturation (as the bundled ones,
  up to 2.3 T) already ends with J close to its limit.
- ``"saturation"``: B = μ0 H + B_s with a given saturation polarization B_s [T] (> J_n), for
  a table that stops before saturation. One node on that line is added at
  H_n + 2 (H* − H_n), H* being where the last interval's secant meets it, so the PCHIP
  interpolation bends the curve from the table onto the asymptote, monotone and C1.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from scipy.interpolate import PchipInterpolator

from . import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .errors import ConfigError
from .tables import search_right

__all__ = ["MU0", "BHCurve", "bh_eval", "bh_scalar", "EXTENSIONS"]

MU0 = 4e-7 * np.pi  # vacuum permeability [H/m]
EXTENSIONS = ("mu0", "saturation")  # continuations of a curve beyond its table


@numba.njit(cache=True, inline="always")
def bh_scalar(b: float, nodes_b, nodes_h, slopes, energy_at_nodes):
    """H(B) [A/m], dH/dB [A/(m T)] and energy density ∫0^B H dB [J/m³] at one |B|."""
    sign = 1.0
    if b < 0.0:
        sign = -1.0
        b = -b
    last = nodes_b.shape[0] - 1
    if b >= nodes_b[last]:
        db = b - nodes_b[last]
        h = nodes_h[last] + db / 4e-7 / np.pi
        w = energy_at_nodes[last] + nodes_h[last] * db + 0.5 * db * db / (4e-7 * np.pi)
        return sign * h, 1.0 / (4e-7 * np.pi), w
    k = search_right(nodes_b, b) - 1
    if k < 0:
        k = 0
    step = nodes_b[k + 1] - nodes_b[k]
    t = (b - nodes_b[k]) / step
    h0, h1 = nodes_h[k], nodes_h[k + 1]
    m0, m1 = slopes[k] * step, slopes[k + 1] * step
    t2 = t * t
    t3 = t2 * t
    h = ((2 * t3 - 3 * t2 + 1) * h0 + (t3 - 2 * t2 + t) * m0
         + (-2 * t3 + 3 * t2) * h1 + (t3 - t2) * m1)
    dh = ((6 * t2 - 6 * t) * h0 + (3 * t2 - 4 * t + 1) * m0 + (-6 * t2 + 6 * t) * h1
          + (3 * t2 - 2 * t) * m1) / step
    t4 = t2 * t2
    w = energy_at_nodes[k] + step * (
        (t4 / 2 - t3 + t) * h0 + (t4 / 4 - 2 * t3 / 3 + t2 / 2) * m0
        + (-t4 / 2 + t3) * h1 + (t4 / 4 - t3 / 3) * m1)
    return sign * h, dh, w


@numba.njit(cache=True)
def bh_eval(b, nodes_b, nodes_h, slopes, energy_at_nodes):
    """Vectorised :func:`bh_scalar` over a 1-D array of B [T]: returns H, dH/dB, w."""
    n = b.shape[0]
    h = np.empty(n)
    dh = np.empty(n)
    w = np.empty(n)
    for j in range(n):
        h[j], dh[j], w[j] = bh_scalar(b[j], nodes_b, nodes_h, slopes, energy_at_nodes)
    return h, dh, w


def _saturation_node(h: np.ndarray, b: np.ndarray, saturation_T: float | None,
                     where: str) -> tuple[np.ndarray, np.ndarray]:
    """The points with one node added on B = μ0 H + B_s (extension "saturation")."""
    if saturation_T is None or not np.isfinite(saturation_T):
        raise ConfigError(f"{where}: extension 'saturation' needs a finite saturation "
                          f"polarization B_s [T], found {saturation_T}")
    polarization = b[-1] - MU0 * h[-1]
    secant = (b[-1] - b[-2]) / (h[-1] - h[-2])
    if saturation_T <= polarization:
        raise ConfigError(f"{where}: expected the saturation polarization above the last "
                          f"point's B - mu0 H = {polarization:.6g} T, found {saturation_T} T")
    if secant <= MU0:
        raise ConfigError(f"{where}: the table already ends at slope mu0 or less "
                          f"(dB/dH = {secant:.6g} H/m): use extension 'mu0'")
    knee_H = h[-1] + (saturation_T - polarization) / (secant - MU0)
    join_H = h[-1] + 2.0 * (knee_H - h[-1])
    return np.append(h, join_H), np.append(b, MU0 * join_H + saturation_T)


@dataclass(frozen=True)
class BHCurve:
    """A B-H curve given by points (H [A/m], B [T]) that start at the origin.

    Build with :meth:`from_points` or :meth:`from_csv`; both validate monotonicity.
    """

    nodes_b: np.ndarray  # [T], strictly increasing from 0
    nodes_h: np.ndarray  # [A/m], strictly increasing from 0
    slopes: np.ndarray  # dH/dB at the nodes [A/(m T)]
    energy_at_nodes: np.ndarray  # ∫0^B H dB at the nodes [J/m³]
    name: str = "bh"

    @classmethod
    def from_points(cls, h_A_per_m, b_T, name: str = "bh", where: str = "B-H table", *,
                    extension: str = "mu0",
                    saturation_polarization_T: float | None = None) -> "BHCurve":
        """The curve through the points (H [A/m], B [T]), continued beyond them by
        ``extension`` (see the module docstring; ``saturation_polarization_T`` is its B_s)."""
        h = np.asarray(h_A_per_m, dtype=float)
        b = np.asarray(b_T, dtype=float)
        if h.ndim != 1 or h.shape != b.shape or h.size < 3:
            raise ConfigError(f"{where}: expected at least 3 (H, B) points, found {h.size}")
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(b))):
            raise ConfigError(f"{where}: expected finite H and B values, found NaN or inf")
        if h[0] != 0.0 or b[0] != 0.0:
            raise ConfigError(f"{where}: expected the curve to start at (H, B) = (0, 0), "
                              f"found ({h[0]}, {b[0]})")
        for label, v in (("H", h), ("B", b)):
            bad = np.nonzero(np.diff(v) <= 0)[0]
            if bad.size:
                k = int(bad[0])
                raise ConfigError(
                    f"{where}: expected {label} strictly increasing, found {label}[{k + 1}] = "
                    f"{v[k + 1]} after {label}[{k}] = {v[k]}")
        if extension == "saturation":
            h, b = _saturation_node(h, b, saturation_polarization_T, where)
        elif extension != "mu0":
            raise ConfigError(f"{where}: expected extension one of {', '.join(EXTENSIONS)}, "
                              f"found {extension!r}")
        elif saturation_polarization_T is not None:
            raise ConfigError(f"{where}: a saturation polarization is used by extension "
                              f"'saturation' only, found extension {extension!r}")
        # Monotone C1 slopes of H(B) (PCHIP); the end slope continues into the μ0 extension when
        # that keeps the last interval monotone (Fritsch-Carlson bound 3 × secant).
        slopes = PchipInterpolator(b, h).derivative()(b)
        secant = (h[-1] - h[-2]) / (b[-1] - b[-2])
        if 1.0 / MU0 <= 3.0 * secant:
            slopes[-1] = 1.0 / MU0
        energy = np.zeros_like(b)
        curve = cls(b, h, slopes, energy, name)
        # Energy at the nodes: exact integral of each Hermite cubic (Simpson is exact for cubics).
        for k in range(b.size - 1):
            mid = 0.5 * (b[k] + b[k + 1])
            hm = bh_eval(np.array([mid]), b, h, slopes, energy)[0][0]
            energy[k + 1] = energy[k] + (b[k + 1] - b[k]) * (h[k] + 4 * hm + h[k + 1]) / 6
        return curve

    @classmethod
    def from_csv(cls, path: str | Path, *, extension: str = "mu0",
                 saturation_polarization_T: float | None = None) -> "BHCurve":
        """The curve of a CSV with columns H_A_per_m, B_T (``#`` lines are comments)."""
        from .tables import read_csv_table
        path = Path(path)
        table = read_csv_table(path, ("H_A_per_m", "B_T"), "B-H table",
                               increasing=("H_A_per_m", "B_T"), min_rows=3)
        return cls.from_points(table["H_A_per_m"], table["B_T"], name=path.stem, where=str(path),
                               extension=extension,
                               saturation_polarization_T=saturation_polarization_T)

    def evaluate(self, b_T) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H [A/m], dH/dB [A/(m T)] and energy density ∫0^B H dB [J/m³] at B [T]."""
        b = np.ascontiguousarray(np.atleast_1d(np.asarray(b_T, dtype=float)).ravel())
        return bh_eval(b, self.nodes_b, self.nodes_h, self.slopes, self.energy_at_nodes)

    def tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The arrays compiled kernels take: (nodes_b, nodes_h, slopes, energy_at_nodes)."""
        return self.nodes_b, self.nodes_h, self.slopes, self.energy_at_nodes
