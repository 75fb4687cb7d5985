"""The inductance-based models: ``literature`` (Eqs 18-19 as printed), ``lumped`` (Eq 15 with
α, force by Eq 16) and ``table`` (L(y) from a CSV, C1 interpolation).

All three describe a pad by a current-independent inductance L(y) of the gap y only, so
ψ = L i, ∂ψ/∂i = L, ∂ψ/∂y = L' i, W = W' = ½ L i², and (except for the literature model,
whose printed Eq 19 is not ½ L' i²) the force is F_y = ∂W'/∂y = ½ L' i². They give no moment
and do not depend on x, z or the angles (the paper's normal problem).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.interpolate import PchipInterpolator

from ..errors import ConfigError
from ..materials import MU0
from ..tables import read_csv_table
from .base import ElectromagneticModel, MagneticState

__all__ = ["InductanceModel", "LiteratureModel", "LumpedModel", "TableModel",
           "literature_inductance", "lumped_inductance"]


def literature_inductance(gap_m, turns, area_m2, path_length_m, relative_permeability):
    """Eq 18: L_id(y) = μ N² A_g / (l + y) and its derivative dL/dy [H, H/m]."""
    numerator = MU0 * relative_permeability * turns**2 * area_m2
    denominator = path_length_m + gap_m
    return numerator / denominator, -numerator / denominator**2


def lumped_inductance(gap_m, turns, area_m2, path_length_m, relative_permeability,
                      alpha, dispersed_gap_m):
    """Eq 15: L(y) = μ N² A_g / (l + y2 (y/y2)^α) and dL/dy; y < 0 is taken as contact."""
    y = np.maximum(gap_m, 0.0)
    numerator = MU0 * relative_permeability * turns**2 * area_m2
    ratio = y / dispersed_gap_m
    denominator = path_length_m + dispersed_gap_m * ratio**alpha
    d_denominator = alpha * ratio ** (alpha - 1.0)
    return numerator / denominator, -numerator * d_denominator / denominator**2


class InductanceModel(ElectromagneticModel):
    """Shared evaluation of every L(y) model; subclasses supply ``inductance(gap)``."""

    def inductance(self, gap_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def force_y(self, current_A: np.ndarray, gap_m: np.ndarray, dl_dy: np.ndarray) -> np.ndarray:
        """Eq 16: F_y = ½ L'(y) i² (negative: attracting)."""
        return 0.5 * dl_dy * current_A**2

    def evaluate(self, current_A, pose) -> MagneticState:
        i, x = self._as_inputs(current_A, pose, self.pads)
        gap = x[:, 1]
        inductance, dl_dy = self.inductance(gap)
        n = self.pads
        dflux = np.zeros((n, 6))
        dflux[:, 1] = dl_dy * i
        force = np.zeros((n, 3))
        force[:, 1] = self.force_y(i, gap, dl_dy)
        energy = 0.5 * inductance * i**2
        return MagneticState(
            flux_linkage_Wb=inductance * i,
            incremental_inductance_H=inductance,
            dflux_dpose=dflux,
            force_N=force,
            moment_Nm=np.zeros((n, 3)),
            energy_J=energy,
            coenergy_J=energy.copy(),
        )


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

    def inductance(self, gap_m):
        return lumped_inductance(gap_m, self.turns, self.area, self.path_length, self.mu_r,
                                 self.alpha, self.dispersed_gap)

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
        self._spline = PchipInterpolator(self.gap_table, self.inductance_table)
        self._slope = self._spline.derivative()
        self.scale = np.broadcast_to(np.asarray(scale, float), (pads,)).copy()

    def inductance(self, gap_m):
        g0, g1 = self.gap_table[0], self.gap_table[-1]
        g = np.clip(gap_m, g0, g1)
        inductance = self._spline(g)
        slope = self._slope(g)
        below = gap_m < g0
        inductance = np.where(below, inductance + slope * (gap_m - g0), inductance)
        slope = np.where(gap_m > g1, 0.0, slope)
        return self.scale * inductance, self.scale * slope

    def describe(self) -> dict[str, Any]:
        return {"model": self.name, "file": str(self.file), "rows": int(self.gap_table.size)}


InductanceFunction = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
