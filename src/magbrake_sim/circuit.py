"""Supply circuit: n pads in parallel (or series) behind one ammeter (Eqs 1, 11, 12
generalised), with supply internal resistance, an optional current limit, winding heating and
constant mutual inductance between neighbouring pads.

Mesh formulation, valid for both topologies: branch (mesh) currents j, pad currents i = B j,
supply current I_s = cᵀ j. Parallel: B = I_n, c = 1_n. Series: B = 1_n, c = [1]. Kirchhoff:

    Bᵀ (L_inc + M) B dj/dt = V_s c − (R_s + R_amm) c cᵀ j − Bᵀ (R(T) i + e_motion)

with L_inc = ∂ψ/∂i per pad (diagonal), M the neighbour mutual inductances and
e_motion = (∂ψ/∂x)·ẋ the motional back-EMF. The current limit is a fold-back: above the limit
the supply voltage drops by R_fold (I_s − I_lim), a stiff droop that approximates a CV/CC
supply without a discrete mode switch.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numba
import numpy as np

from . import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .config import PadParameters, RigConfig
from .errors import ConfigError
from .tables import read_csv_table, search_right

__all__ = ["SupplyProfile", "SupplyCircuit", "CURRENT_LIMIT_FOLDBACK_OHM"]

CURRENT_LIMIT_FOLDBACK_OHM = 100.0  # droop resistance above the current limit
NO_CURRENT_LIMIT = -1.0  # the kernels' encoding of "no current limit"
PROFILE_HOLD, PROFILE_STEPS, PROFILE_LINEAR = 0, 1, 2  # kinds of tabulated supply profiles


@numba.njit(cache=True, inline="always")
def profile_value(kind: int, times_s, values_V, t_s: float) -> float:
    """A tabulated supply profile at t: steps (the value of the last time <= t, the first
    value before it) or linear interpolation held at both ends (ramp, CSV)."""
    k = search_right(times_s, t_s) - 1
    if kind == PROFILE_LINEAR:
        # np.interp's formula (held at both ends), written out (see tables.search_right).
        last = times_s.shape[0] - 1
        if t_s != t_s:  # NaN
            return t_s
        if t_s >= times_s[last]:
            return values_V[last]
        if k < 0:
            return values_V[0]
        slope = (values_V[k + 1] - values_V[k]) / (times_s[k + 1] - times_s[k])
        return slope * (t_s - times_s[k]) + values_V[k]
    return values_V[max(k, 0)]


@numba.njit(cache=True)
def profile_rate(kind: int, times_s, values_V, t_s: float) -> float:
    """d/dt of :func:`profile_value` [V/s]: the slope of the linear segment holding t (the
    later one at a node, as a forward difference takes it), 0 for steps, a hold and outside
    the table."""
    if kind != PROFILE_LINEAR:
        return 0.0
    k = search_right(times_s, t_s) - 1
    if k < 0 or k >= times_s.shape[0] - 1:
        return 0.0
    return (values_V[k + 1] - values_V[k]) / (times_s[k + 1] - times_s[k])


@numba.njit(cache=True, inline="always")
def foldback(set_voltage_V: float, supply_current_A: float, limit_A: float) -> tuple[float, float]:
    """Effective supply voltage [V] above the current limit (fold-back droop) and its slope
    −dV/dI_s [Ω] (0 below the limit)."""
    if limit_A != NO_CURRENT_LIMIT and supply_current_A > limit_A:
        return (set_voltage_V - CURRENT_LIMIT_FOLDBACK_OHM * (supply_current_A - limit_A),
                CURRENT_LIMIT_FOLDBACK_OHM)
    return set_voltage_V, 0.0


@numba.njit(cache=True, inline="always")
def power_and_loss(set_voltage_V: float, voltage_V: float, supply_current_A: float,
                   common_resistance_ohm: float, winding_loss_W: float) -> tuple[float, float]:
    """Supply power V_set I_s and resistive loss [W]; the fold-back droop dissipates inside
    the supply."""
    return (set_voltage_V * supply_current_A,
            common_resistance_ohm * supply_current_A**2 + winding_loss_W
            + (set_voltage_V - voltage_V) * supply_current_A)


@numba.njit(cache=True, inline="always")
def parallel_rates(set_voltage_V, supply_current_A, common_resistance_ohm, limit_A, current_A,
                   temperature_C, incremental_inductance_H, motional_emf_V, r20_ohm, alpha_per_K,
                   thermal_enabled, heat_capacity_J_per_K, thermal_resistance_K_per_W,
                   ambient_C, multiplicity, dj_out, dtemp_out) -> tuple[float, float]:
    """Parallel pads without mutual coupling (diagonal inductance): di_k/dt [A/s] and
    dT_k/dt [K/s]; returns (supply power V_set I_s, resistive loss) [W] at this state.
    The supply current is an argument so that a block Jacobian can hold it fixed.
    ``multiplicity[k]``: how many identical pads entry k stands for (1 each, unless the
    compiled integrator groups identical pads; the loss counts each of them)."""
    v, _ = foldback(set_voltage_V, supply_current_A, limit_A)
    common = v - common_resistance_ohm * supply_current_A
    loss = 0.0
    for k in range(current_A.shape[0]):
        i = current_A[k]
        r = r20_ohm[k] * (1.0 + alpha_per_K[k] * (temperature_C[k] - 20.0))
        dj_out[k] = (common - r * i - motional_emf_V[k]) / incremental_inductance_H[k]
        dtemp_out[k] = ((r * i * i
                         - (temperature_C[k] - ambient_C[k]) / thermal_resistance_K_per_W[k])
                        / heat_capacity_J_per_K[k]) if thermal_enabled[k] else 0.0
        loss += multiplicity[k] * r * i * i
    return power_and_loss(set_voltage_V, v, supply_current_A, common_resistance_ohm, loss)


class SupplyProfile:
    """Supply voltage set-point V(t) [V]: constant, steps, ramp or a CSV time series."""

    def __init__(self, function: Callable[[float], float], description: str,
                 table: tuple[int, np.ndarray, np.ndarray] | None = None) -> None:
        self._function = function
        self.description = description
        self.table = table  # (kind, times, values) for compiled integrators, when tabulated

    @classmethod
    def tabulated(cls, kind: int, times_s, values_V, description: str) -> "SupplyProfile":
        times = np.ascontiguousarray(times_s, dtype=float)
        values = np.ascontiguousarray(values_V, dtype=float)
        return cls(lambda t: profile_value(kind, times, values, t), description,
                   (kind, times, values))

    def __call__(self, t_s: float) -> float:
        return float(self._function(t_s))

    @classmethod
    def from_config(cls, cfg: RigConfig) -> "SupplyProfile":
        s = cfg.supply
        if s.profile == "constant":
            v = s.voltage_V
            return cls.tabulated(PROFILE_HOLD, [0.0], [v], f"constant {v:g} V")
        if s.profile == "steps":
            times = np.array([st.t_s for st in s.steps])
            values = np.array([st.voltage_V for st in s.steps])
            v0 = s.voltage_V
            # Before the first step the initial value holds: a node at -inf carries it.
            return cls.tabulated(PROFILE_STEPS, np.r_[-np.inf, times], np.r_[v0, values],
                                 f"{len(times)} steps from {v0:g} V")
        if s.profile == "ramp":
            t0, t1, v0, v1 = s.ramp_start_s, s.ramp_end_s, s.voltage_V, s.ramp_end_voltage_V
            return cls.tabulated(PROFILE_LINEAR, [t0, t1], [v0, v1],
                                 f"ramp {v0:g} V -> {v1:g} V over [{t0:g}, {t1:g}] s")
        path = cfg.data_path(s.csv_file or "")
        csv_t, csv_v = _read_voltage_csv(path)
        return cls.tabulated(PROFILE_LINEAR, csv_t, csv_v, f"CSV {path.name} ({csv_t.size} rows)")


def _read_voltage_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    table = read_csv_table(path, ("t_s", "voltage_V"), "supply CSV", increasing="t_s")
    return table["t_s"], table["voltage_V"]


# Rows of SupplyCircuit.pad_table: each pad's winding resistance at 20 °C [Ω], its temperature
# coefficient [1/K], whether it heats (1.0/0.0), heat capacity [J/K], thermal resistance to
# ambient [K/W], ambient and initial temperatures [°C]. The compiled integrator's Model.circuit
# is the first PAD_CIRCUIT rows, transposed.
(PAD_R20, PAD_ALPHA, PAD_THERMAL, PAD_HEAT_CAPACITY, PAD_THERMAL_RESISTANCE, PAD_AMBIENT,
 PAD_INITIAL) = range(7)
PAD_CIRCUIT = 6


@dataclass
class CircuitParameters:
    topology: str
    resistance_20C_ohm: np.ndarray  # (n,)
    common_resistance_ohm: float  # R_s + R_amm
    supply_resistance_ohm: float
    ammeter_resistance_ohm: float
    mutual_inductance_H: float
    current_limit_A: float | None
    thermal_enabled: np.ndarray  # (n,) bool
    alpha_per_K: np.ndarray
    heat_capacity_J_per_K: np.ndarray
    thermal_resistance_K_per_W: np.ndarray
    ambient_C: np.ndarray
    initial_C: np.ndarray


class SupplyCircuit:
    """The electrical sub-model: branch currents and winding temperatures."""

    def __init__(self, cfg: RigConfig, pads: list[PadParameters] | None = None) -> None:
        """``pads``: cfg.pad_parameters() when the caller has them already."""
        pads = cfg.pad_parameters() if pads is None else pads
        n = len(pads)
        c = cfg.circuit
        self.pads = n
        self.topology = c.topology
        self.profile = SupplyProfile.from_config(cfg)
        # The per-pad values, one conversion for all (rows: PAD_*).
        self.pad_table = np.array([
            (p.resistance_ohm, p.thermal.resistance_temperature_coefficient_per_K,
             float(p.thermal.enabled), p.thermal.heat_capacity_J_per_K,
             p.thermal.thermal_resistance_K_per_W, p.thermal.ambient_temperature_C,
             p.thermal.initial_temperature_C) for p in pads]).T.copy()
        table = self.pad_table
        self.params = CircuitParameters(
            topology=c.topology,
            resistance_20C_ohm=table[PAD_R20],
            common_resistance_ohm=c.supply_resistance_ohm + c.ammeter_resistance_ohm,
            supply_resistance_ohm=c.supply_resistance_ohm,
            ammeter_resistance_ohm=c.ammeter_resistance_ohm,
            mutual_inductance_H=c.mutual_inductance_H,
            current_limit_A=c.current_limit_A,
            thermal_enabled=table[PAD_THERMAL] != 0.0,
            alpha_per_K=table[PAD_ALPHA], heat_capacity_J_per_K=table[PAD_HEAT_CAPACITY],
            thermal_resistance_K_per_W=table[PAD_THERMAL_RESISTANCE],
            ambient_C=table[PAD_AMBIENT], initial_C=table[PAD_INITIAL],
        )
        if c.topology == "parallel":
            self.branch_matrix = np.eye(n)  # B
            self.supply_vector = np.ones(n)  # c
        else:
            self.branch_matrix = np.ones((n, 1))
            self.supply_vector = np.ones(1)
        self.branches = self.branch_matrix.shape[1]
        mutual = np.zeros((n, n))
        if c.mutual_inductance_H and n > 1:
            k = np.arange(n - 1)
            mutual[k, k + 1] = mutual[k + 1, k] = c.mutual_inductance_H
        self.mutual_matrix = mutual
        self._diagonal = c.topology == "parallel" and not (c.mutual_inductance_H and n > 1)
        self._single = np.ones(n)  # parallel_rates' multiplicity: every pad counted once
        self._check_mutual(cfg)

    def _check_mutual(self, cfg: RigConfig) -> None:
        if self.params.mutual_inductance_H < 0:
            raise ConfigError(f"{cfg.source or '<configuration>'}: circuit.mutual_inductance_H: "
                              f"expected >= 0, found {self.params.mutual_inductance_H}")

    # -- state helpers -------------------------------------------------------------------
    def initial_branch_currents(self) -> np.ndarray:
        return np.zeros(self.branches)

    def pad_currents(self, branch_currents: np.ndarray) -> np.ndarray:
        return self.branch_matrix @ branch_currents

    def supply_current(self, branch_currents: np.ndarray) -> float:
        return float(self.supply_vector @ branch_currents)

    def resistance_ohm(self, temperature_C: np.ndarray) -> np.ndarray:
        p = self.params
        return p.resistance_20C_ohm * (1.0 + p.alpha_per_K * (temperature_C - 20.0))

    def steady_current_A(self, supply_voltage_V: float, temperature_C: np.ndarray | None = None):
        """Ammeter current at steady state (no motion): V / (R_s + R_amm + R_eq)."""
        r = self.resistance_ohm(self.params.initial_C if temperature_C is None else temperature_C)
        r_eq = 1.0 / np.sum(1.0 / r) if self.topology == "parallel" else np.sum(r)
        return supply_voltage_V / (self.params.common_resistance_ohm + r_eq)

    @property
    def limit_A(self) -> float:
        """The current limit as the kernels take it (NO_CURRENT_LIMIT when there is none)."""
        limit = self.params.current_limit_A
        return NO_CURRENT_LIMIT if limit is None else float(limit)

    @property
    def diagonal(self) -> bool:
        """Parallel pads without mutual coupling: the inductance matrix is diagonal."""
        return self._diagonal

    def effective_supply_voltage(self, set_voltage_V: float, supply_current_A: float) -> float:
        return foldback(float(set_voltage_V), float(supply_current_A), self.limit_A)[0]

    # -- dynamics ------------------------------------------------------------------------
    def branch_inductance(self, incremental_inductance_H: np.ndarray) -> np.ndarray:
        b = self.branch_matrix
        return b.T @ ((np.diag(incremental_inductance_H) + self.mutual_matrix) @ b)

    def derivatives(self, set_voltage_V: float, branch_currents: np.ndarray,
                    temperature_C: np.ndarray, incremental_inductance_H: np.ndarray,
                    motional_emf_V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dj/dt [A/s] and dT/dt [K/s]."""
        if self._diagonal:  # parallel pads without mutual coupling: L is diagonal
            p = self.params
            j = np.ascontiguousarray(branch_currents, dtype=float)
            dj, dtemp = np.empty(self.pads), np.empty(self.pads)
            parallel_rates(float(set_voltage_V), float(j.sum()), p.common_resistance_ohm,
                           self.limit_A, j, np.ascontiguousarray(temperature_C, dtype=float),
                           np.ascontiguousarray(incremental_inductance_H, dtype=float),
                           np.ascontiguousarray(motional_emf_V, dtype=float),
                           p.resistance_20C_ohm, p.alpha_per_K, p.thermal_enabled,
                           p.heat_capacity_J_per_K, p.thermal_resistance_K_per_W, p.ambient_C,
                           self._single, dj, dtemp)
            return dj, dtemp
        b, c = self.branch_matrix, self.supply_vector
        i = b @ branch_currents
        supply = float(c @ branch_currents)
        v = self.effective_supply_voltage(set_voltage_V, supply)
        r = self.resistance_ohm(temperature_C)
        rhs = (v * c - self.params.common_resistance_ohm * c * supply
               - b.T @ (r * i + motional_emf_V))
        dj = np.linalg.solve(self.branch_inductance(incremental_inductance_H), rhs)
        return dj, self.temperature_rate(temperature_C, r, i)

    def temperature_rate(self, temperature_C, resistance_ohm, pad_current_A) -> np.ndarray:
        p = self.params
        rate = ((resistance_ohm * pad_current_A**2
                 - (temperature_C - p.ambient_C) / p.thermal_resistance_K_per_W)
                / p.heat_capacity_J_per_K)
        return np.where(p.thermal_enabled, rate, 0.0)

    def step(self, dt_s: float, set_voltage_V: float, branch_currents: np.ndarray,
             temperature_C: np.ndarray, incremental_inductance_H: np.ndarray,
             motional_emf_V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One backward-Euler step of the (linear in j) circuit, with the flux-linkage
        sensitivities of the start of the step: returns (j, T) at t + dt."""
        b, c = self.branch_matrix, self.supply_vector
        r = self.resistance_ohm(temperature_C)
        common = self.params.common_resistance_ohm
        supply = float(c @ branch_currents)
        v = set_voltage_V
        limit = self.params.current_limit_A
        if limit is not None and supply > limit:
            common = common + CURRENT_LIMIT_FOLDBACK_OHM
            v = set_voltage_V + CURRENT_LIMIT_FOLDBACK_OHM * limit
        if self._diagonal:
            # Parallel pads without mutual coupling: the matrix is diagonal plus the common
            # resistance's rank one (dt R_c c c^T, c = 1), solved by Sherman-Morrison in O(n).
            diagonal = incremental_inductance_H + dt_s * r
            y = (incremental_inductance_H * branch_currents
                 + dt_s * (v - np.asarray(motional_emf_V))) / diagonal
            u = 1.0 / diagonal
            k = dt_s * common
            j = y - u * (k * y.sum() / (1.0 + k * u.sum()))
            return j, temperature_C + dt_s * self.temperature_rate(temperature_C, r, j)
        inductance = self.branch_inductance(incremental_inductance_H)
        matrix = inductance + dt_s * (common * np.outer(c, c) + b.T @ (r[:, None] * b))
        rhs = inductance @ branch_currents + dt_s * (v * c - b.T @ motional_emf_V)
        j = np.linalg.solve(matrix, rhs)
        i = b @ j
        temperature = temperature_C + dt_s * self.temperature_rate(temperature_C, r, i)
        return j, temperature

    def mutual_energy_J(self, pad_current_A: np.ndarray) -> float:
        return 0.5 * float(pad_current_A @ self.mutual_matrix @ pad_current_A)
