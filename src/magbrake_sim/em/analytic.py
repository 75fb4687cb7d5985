"""The inductance-based models: ``literature`` (Eqs 18-19 as printed), ``lumped`` (Eq 15 with
α, force by Eq 16) and ``table`` (L(y) from a CSV, C1 interpolation).

All three describe a pad by a current-independent inductance L(y) of the gap y only, so
ψ = L i, ∂ψ/∂i = L, ∂ψ/∂y = L' i, W = W' = ½ L i², and (except for the literature model,
whose printed Eq 19 is not ½ L' i²) the force is F_y = ∂W'/∂y = ½ L' i². They give no moment
and do not depend on x, z or the angles (the paper's normal problem).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numba
import numpy as np
from scipy.interpolate import PchipInterpolator

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..errors import ConfigError
from ..materials import MU0
from ..tables import read_csv_table, search_right
from .base import ElectromagneticModel, MagneticState
from .magnetic_circuit import OUT_COLUMNS, state_from_packed

__all__ = ["InductanceModel", "LiteratureModel", "LumpedModel", "TableModel",
           "literature_inductance", "lumped_inductance"]


def literature_inductance(gap_m, turns, area_m2, path_length_m, relative_permeability):
    """Eq 18: L_id(y) = μ N² A_g / (l + y) and its derivative dL/dy [H, H/m]."""
    numerator = MU0 * relative_permeability * turns**2 * area_m2
    denominator = path_length_m + gap_m
    return numerator / denominator, -numerator / denominator**2


@numba.njit(cache=True, inline="always")
def _lumped_scalar(gap_m, turns, area_m2, path_length_m, relative_permeability, alpha,
                   dispersed_gap_m):
    """Eq 15 for one pad: L(y) [H] and dL/dy [H/m]; y < 0 is taken as contact."""
    y = max(gap_m, 0.0)
    numerator = MU0 * relative_permeability * turns**2 * area_m2
    ratio = y / dispersed_gap_m
    denominator = path_length_m + dispersed_gap_m * ratio**alpha
    d_denominator = alpha * ratio ** (alpha - 1.0)
    return numerator / denominator, -numerator * d_denominator / denominator**2


@numba.njit(cache=True)
def _lumped_array(gap_m, turns, area_m2, path_length_m, relative_permeability, alpha,
                  dispersed_gap_m, inductance_out, slope_out):
    for k in range(gap_m.shape[0]):
        inductance_out[k], slope_out[k] = _lumped_scalar(
            gap_m[k], turns[k], area_m2[k], path_length_m[k], relative_permeability, alpha,
            dispersed_gap_m)


def lumped_inductance(gap_m, turns, area_m2, path_length_m, relative_permeability,
                      alpha, dispersed_gap_m):
    """Eq 15: L(y) = μ N² A_g / (l + y2 (y/y2)^α) and dL/dy; y < 0 is taken as contact."""
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                   for v in (gap_m, turns, area_m2, path_length_m)))
    shape = arrays[0].shape
    flat = [np.ascontiguousarray(a).ravel() for a in arrays]
    inductance, slope = np.empty(flat[0].size), np.empty(flat[0].size)
    _lumped_array(*flat, float(relative_permeability), float(alpha), float(dispersed_gap_m),
                  inductance, slope)
    return inductance.reshape(shape), slope.reshape(shape)


@numba.njit(cache=True, inline="always")
def eq16_force(dl_dy, current_A):
    """Eq 16: F_y = ½ L'(y) i² (negative: attracting); scalars or arrays."""
    return 0.5 * dl_dy * current_A * current_A


@numba.njit(cache=True, inline="always")
def _fill_inductance(out, p, current_A, inductance_H, dl_dy, force_y_N):
    """One pad of an L(y) model in the compiled EM output layout (see OUT_COLUMNS)."""
    for c in range(out.shape[1]):
        out[p, c] = 0.0
    out[p, 0] = inductance_H * current_A
    out[p, 1] = inductance_H
    out[p, 3] = dl_dy * current_A
    out[p, 9] = force_y_N
    out[p, 14] = 0.5 * inductance_H * current_A * current_A
    out[p, 15] = out[p, 14]


@numba.njit(cache=True)
def inductance_packed_state(current_A, inductance_H, dl_dy, force_y_N, out):
    for p in range(current_A.shape[0]):
        _fill_inductance(out, p, current_A[p], inductance_H[p], dl_dy[p], force_y_N[p])


@numba.njit(cache=True, inline="always")
def lumped_packed(current, pose, params, tables, guess, out):
    """The lumped model over n pads in the compiled EM kernels' common signature; params
    (n, 6): turns, A_g, l, μr, α, y2."""
    for p in range(current.shape[0]):
        inductance, slope = _lumped_scalar(pose[p, 1], params[p, 0], params[p, 1], params[p, 2],
                                           params[p, 3], params[p, 4], params[p, 5])
        _fill_inductance(out, p, current[p], inductance, slope, eq16_force(slope, current[p]))


@numba.njit(cache=True, inline="always")
def _table_scalar(gap_m, nodes, values, slopes):
    """The C1 (PCHIP) table interpolant and its slope at one gap, with the stated
    extrapolation: linear below the first gap, held above the last."""
    last = nodes.shape[0] - 1
    g = min(max(gap_m, nodes[0]), nodes[last])
    k = min(max(search_right(nodes, g) - 1, 0), last - 1)
    step = nodes[k + 1] - nodes[k]
    t = (g - nodes[k]) / step
    t2 = t * t
    t3 = t2 * t
    y0, y1, m0, m1 = values[k], values[k + 1], slopes[k] * step, slopes[k + 1] * step
    value = ((2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * m0
             + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * m1)
    slope = ((6 * t2 - 6 * t) * y0 + (3 * t2 - 4 * t + 1) * m0 + (-6 * t2 + 6 * t) * y1
             + (3 * t2 - 2 * t) * m1) / step
    if gap_m < nodes[0]:
        value += slope * (gap_m - nodes[0])
    elif gap_m > nodes[last]:
        slope = 0.0
    return value, slope


@numba.njit(cache=True)
def _table_array(gap_m, nodes, values, slopes, scale, inductance_out, slope_out):
    for k in range(gap_m.shape[0]):
        value, slope = _table_scalar(gap_m[k], nodes, values, slopes)
        inductance_out[k], slope_out[k] = scale[k] * value, scale[k] * slope


@numba.njit(cache=True, inline="always")
def table_packed(current, pose, params, tables, guess, out):
    """The table model over n pads in the compiled EM kernels' common signature; params
    (n, 1): scale; tables: [m, gaps (m), L (m), PCHIP slopes (m)]."""
    m = int(tables[0])
    nodes, values, slopes = tables[1:1 + m], tables[1 + m:1 + 2 * m], tables[1 + 2 * m:1 + 3 * m]
    for p in range(current.shape[0]):
        value, slope = _table_scalar(pose[p, 1], nodes, values, slopes)
        inductance, dl_dy = params[p, 0] * value, params[p, 0] * slope
        _fill_inductance(out, p, current[p], inductance, dl_dy, eq16_force(dl_dy, current[p]))


class InductanceModel(ElectromagneticModel):
    """Shared evaluation of every L(y) model; subclasses supply ``inductance(gap)``."""

    stateless = True  # evaluate keeps nothing but packed(), a function of the parameters
    _packed: tuple[np.ndarray, np.ndarray] | None = None  # packed(), once evaluated through it

    def inductance(self, gap_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(parameters, tables) of the model's compiled kernel, for the models that have one."""
        raise NotImplementedError

    def force_y(self, current_A: np.ndarray, gap_m: np.ndarray, dl_dy: np.ndarray) -> np.ndarray:
        """Eq 16: F_y = ½ L'(y) i² (negative: attracting)."""
        return eq16_force(dl_dy, current_A)

    def evaluate(self, current_A, pose) -> MagneticState:
        i, x = self._as_inputs(current_A, pose, self.pads)
        i = np.ascontiguousarray(i)
        gap = x[:, 1]
        inductance, dl_dy = self.inductance(gap)
        force_y = np.ascontiguousarray(self.force_y(i, gap, dl_dy), dtype=float)
        out = np.empty((self.pads, OUT_COLUMNS))
        inductance_packed_state(i, np.ascontiguousarray(inductance, dtype=float),
                                np.ascontiguousarray(dl_dy, dtype=float), force_y, out)
        return state_from_packed(out)

    def _evaluate_packed(self, kernel, current_A, pose) -> MagneticState:
        """:meth:`evaluate` through the model's compiled kernel of the common signature (the
        same scalar operations as the generic path, without its array passes): for the models
        with :meth:`packed` parameters, fixed once the model is used."""
        i, x = self._as_inputs(current_A, pose, self.pads)
        if self._packed is None:
            self._packed = self.packed()
        out = np.empty((self.pads, OUT_COLUMNS))
        kernel(np.ascontiguousarray(i), np.ascontiguousarray(x), *self._packed, _NO_GUESS, out)
        return state_from_packed(out)


_NO_GUESS = np.zeros(0)  # the L(y) kernels keep no warm start


class LiteratureModel(InductanceModel):
    """The literature ("ideal") model, Eqs 18-19 exactly as printed in the paper.

    Eq 19, F = μ0 N² A_g i² / (l + y)², is applied as an attraction (−y). It is not the
    virtual-work force of Eq 18's inductance: it is 2/μ_r times ½ L_id' i², so this model is
    *not* energy consistent (``energy_consistent = False``), as in the paper.
    """

    name = "literature"
    energy_consistent = False

    def __init__(self, pads: int, *, turns, air_gap_area_m2, path_length_m,
                 relative_permeability) -> None:
        super().__init__(pads)
        self.turns = np.broadcast_to(np.asarray(turns, float), (pads,)).copy()
        self.area = np.broadcast_to(np.asarray(air_gap_area_m2, float), (pads,)).copy()
        self.path_length = np.broadcast_to(np.asarray(path_length_m, float), (pads,)).copy()
        self.mu_r = float(relative_permeability)

    def inductance(self, gap_m):
        return literature_inductance(gap_m, self.turns, self.area, self.path_length, self.mu_r)

    def force_y(self, current_A, gap_m, dl_dy):
        return -MU0 * self.turns**2 * self.area * current_A**2 / (self.path_length + gap_m) ** 2

    def describe(self) -> dict[str, Any]:
        return {"model": self.name, "relative_permeability": self.mu_r,
                "inductance_at_contact_H": float(self.inductance(np.zeros(1))[0][0])}


class LumpedModel(InductanceModel):
    """The paper's lumped model: Eq 15 inductance, Eq 16 force (energy consistent)."""

    name = "lumped"

    def __init__(self, pads: int, *, turns, air_gap_area_m2, path_length_m,
                 relative_permeability, alpha, dispersed_gap_m) -> None:
        super().__init__(pads)
        self.turns = np.broadcast_to(np.asarray(turns, float), (pads,)).copy()
        self.area = np.broadcast_to(np.asarray(air_gap_area_m2, float), (pads,)).copy()
        self.path_length = np.broadcast_to(np.asarray(path_length_m, float), (pads,)).copy()
        self.mu_r = float(relative_permeability)
        self.alpha = float(alpha)
        self.dispersed_gap = float(dispersed_gap_m)
        self._packed = None

    def evaluate(self, current_A, pose) -> MagneticState:
        return self._evaluate_packed(lumped_packed, current_A, pose)

    def inductance(self, gap_m):
        return lumped_inductance(gap_m, self.turns, self.area, self.path_length, self.mu_r,
                                 self.alpha, self.dispersed_gap)

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(parameters (n, 6), tables) as :func:`lumped_packed` takes them."""
        n = self.pads
        params = np.column_stack([self.turns, self.area, self.path_length, np.full(n, self.mu_r),
                                  np.full(n, self.alpha), np.full(n, self.dispersed_gap)])
        return np.ascontiguousarray(params), np.zeros(1)

    def describe(self) -> dict[str, Any]:
        return {"model": self.name, "alpha": self.alpha, "relative_permeability": self.mu_r,
                "dispersed_gap_m": self.dispersed_gap,
                "inductance_at_contact_H": float(self.inductance(np.zeros(1))[0][0])}


def _read_inductance_table(path: Path) -> tuple[np.ndarray, np.ndarray]:
    table = read_csv_table(path, ("gap_m", "inductance_H"), "inductance table", increasing="gap_m")
    if np.any(table["inductance_H"] <= 0):
        raise ConfigError(f"{path}: expected inductance_H > 0, found {table['inductance_H'].min()}")
    return table["gap_m"], table["inductance_H"]


class TableModel(InductanceModel):
    """L(y) from a CSV table (columns ``gap_m``, ``inductance_H``), e.g. extracted from the
    complete model as Section 3.2.2 prescribes.

    Interpolation: monotone cubic (PCHIP), so L and dL/dy are continuous. Extrapolation:
    below the first gap linearly with the end slope (C1, covers contact penetration); above
    the last gap L is held at its last value (no force: the field is dispersed there).
    The table can be scaled per pad by ``scale`` (e.g. N² for a different turn count).
    """

    name = "table"

    def __init__(self, pads: int, *, file: str | Path, scale=1.0) -> None:
        super().__init__(pads)
        self.file = Path(file)
        self.gap_table, self.inductance_table = _read_inductance_table(self.file)
        # PCHIP node slopes; the compiled Hermite evaluation (_table_scalar) is the interpolant.
        self.slope_table = PchipInterpolator(self.gap_table, self.inductance_table).derivative()(
            self.gap_table)
        self.scale = np.broadcast_to(np.asarray(scale, float), (pads,)).copy()
        self._packed = None

    def evaluate(self, current_A, pose) -> MagneticState:
        return self._evaluate_packed(table_packed, current_A, pose)

    def inductance(self, gap_m):
        gap = np.ascontiguousarray(np.broadcast_to(np.asarray(gap_m, float), (self.pads,)))
        inductance, slope = np.empty(self.pads), np.empty(self.pads)
        _table_array(gap, self.gap_table, self.inductance_table, self.slope_table, self.scale,
                     inductance, slope)
        return inductance, slope

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(parameters (n, 1), tables) as :func:`table_packed` takes them."""
        tables = np.concatenate([[self.gap_table.size], self.gap_table, self.inductance_table,
                                 self.slope_table])
        return np.ascontiguousarray(self.scale[:, None]), tables

    def describe(self) -> dict[str, Any]:
        return {"model": self.name, "file": str(self.file), "rows": int(self.gap_table.size)}
