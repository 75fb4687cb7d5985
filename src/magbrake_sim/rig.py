"""The rig: supply circuit + electromagnetic model + pad mechanics + test sequence, coupled.

Two ways to advance the coupled system share every sub-model:
- :meth:`Rig.derivatives` is the monolithic right-hand side for the stiff integrator;
- :meth:`Rig.step` is the fixed-step partitioned scheme the ROS graph also runs within one
  tick: (1) circuit (backward Euler with the flux-linkage sensitivities of the start of the
  step) and (2) mechanics (semi-implicit, contact implicit, with the magnetic force and moment
  of the start of the step), independent of each other, then (3) electromagnetics at the new
  currents and pose, the next step's start: one EM evaluation per step. Its splitting error
  is first order in the step (docs/nodes.md compares it with a variant that evaluates the EM
  model twice per step).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .circuit import SupplyCircuit, power_and_loss
from .config import RigConfig, load_config
from .em import ElectromagneticModel, MagneticState, create_model
from .mechanics import MechanicalState, PadMechanics
from .sequence import Observation, TestSequence

__all__ = ["Rig", "RigState"]

# Built EM models by what they are built from, for the models whose construction costs
# milliseconds (B-H and L(y) tables, PCHIP slopes) to tens of milliseconds (flux_map: reading
# its map and fitting the co-energy spline), comparable to a short run: a rig built again from
# the same configuration reuses the earlier build (benchmarks/results_core.md measures it):
# the build itself for a stateless model, else its ``copy_for_run`` (warm starts and buffers
# are run state). Beside each model, what is computed from its construction alone for the
# rigs that reuse it (``Rig.compiled_em``: the compiled integrator's packing of the model,
# costly for a flux map). A flux map is keyed by the pad it is computed for (geometry,
# materials, mesh controls: what names its map file).
_EM_CACHE: dict[tuple, tuple[ElectromagneticModel, dict]] = {}
_EM_CACHE_SIZE = 16
_EM_DATA_FILES = {"literature": (), "lumped": (), "table": ("table.file",),
                  "magnetic_circuit": ("magnetic_circuit.core_bh_file",
                                       "magnetic_circuit.rail_bh_file"),
                  "flux_map": ()}


def _em_model(cfg: RigConfig) -> tuple[ElectromagneticModel, dict]:
    """create_model(cfg's model, cfg), from an identical earlier build (same model and pad
    sections, same data files by modification time) for the models of _EM_DATA_FILES (its
    copy_for_run), with the values derived from that build (see _EM_CACHE)."""
    name = cfg.electromagnetic.model
    if name not in _EM_DATA_FILES:
        return create_model(name, cfg), {}
    stamps = []
    for dotted in _EM_DATA_FILES[name]:
        section, option = dotted.split(".")
        path = cfg.data_path(getattr(getattr(cfg.electromagnetic, section), option))
        try:
            stamps.append((str(path), os.stat(path).st_mtime_ns))
        except OSError:
            return create_model(name, cfg), {}  # let the model report the missing file
    # The sections a model is built from (a flux map's pad geometry comes from the pads and
    # electromagnetic sections too), the file relative data paths resolve against, the data
    # files' times.
    key = (name, cfg.electromagnetic.model_dump_json(), cfg.pads.model_dump_json(),
           cfg.source, tuple(stamps))
    entry = _EM_CACHE.get(key)
    if entry is None:
        entry = (create_model(name, cfg), {})
        if len(_EM_CACHE) >= _EM_CACHE_SIZE:
            _EM_CACHE.pop(next(iter(_EM_CACHE)))
        _EM_CACHE[key] = entry
    return entry[0].copy_for_run(), entry[1]


def supply_power_and_loss_W(circuit: SupplyCircuit, set_voltage_V: float,
                            supply_current_A: float, resistance_ohm: np.ndarray,
                            pad_current_A: np.ndarray) -> tuple[float, float]:
    """Supply power V_set I_s and resistive loss [W]: windings of ``resistance_ohm``, the
    common resistance, and the fold-back droop, which dissipates inside the supply."""
    v = circuit.effective_supply_voltage(set_voltage_V, supply_current_A)
    return power_and_loss(float(set_voltage_V), v, supply_current_A,
                          circuit.params.common_resistance_ohm,
                          float(np.sum(resistance_ohm * pad_current_A * pad_current_A)))


def field_work_J(generalized_force_start: np.ndarray, generalized_force_end: np.ndarray,
                 pose_start: np.ndarray, pose_end: np.ndarray) -> float:
    """Work done by the field on the pads over a step (trapezoidal rule in the generalised
    force along the face poses' change)."""
    return float(np.sum(0.5 * (generalized_force_start + generalized_force_end)
                        * (pose_end - pose_start)))


def energy_balance(supply_J: float, resistive_loss_J: float, magnetic_energy_J: float,
                   mechanical_work_J: float) -> dict[str, float]:
    """The summary's energy balance of a run (magnetic energy: its change over the run)."""
    residual = supply_J - resistive_loss_J - magnetic_energy_J - mechanical_work_J
    return {"supply_J": supply_J, "resistive_loss_J": resistive_loss_J,
            "magnetic_energy_J": magnetic_energy_J, "mechanical_work_J": mechanical_work_J,
            "residual_J": residual,
            "relative_residual": residual / supply_J if supply_J else 0.0}


@dataclass
class RigState:
    """Everything that evolves. Energies are running integrals for the energy balance."""

    t_s: float
    branch_current_A: np.ndarray  # (m,) mesh currents (m = n parallel, 1 series)
    temperature_C: np.ndarray  # (n,)
    mech: MechanicalState
    supply_energy_J: float = 0.0  # ∫ V_s I_s dt (at the supply terminals, before R_s)
    resistive_loss_J: float = 0.0  # ∫ (R_s + R_amm) I_s² + Σ R_k i_k² dt
    mechanical_work_J: float = 0.0  # ∫ Q_em · ẋ dt: work done by the field on the pads
    magnetic: MagneticState | None = field(default=None, repr=False)

    def copy(self) -> "RigState":
        return RigState(self.t_s, self.branch_current_A.copy(), self.temperature_C.copy(),
                        self.mech.copy(), self.supply_energy_J, self.resistive_loss_J,
                        self.mechanical_work_J, self.magnetic)


class Rig:
    """A configured rig; see the module docstring."""

    def __init__(self, cfg: RigConfig, em: ElectromagneticModel | None = None) -> None:
        self.cfg = cfg
        self.pads = cfg.pads.count
        pad_parameters = cfg.pad_parameters()
        self.circuit = SupplyCircuit(cfg, pad_parameters)  # first: its errors are reported first
        # _em_derived: values computed from the EM model's construction alone, shared by the
        # rigs that reuse the same build (see compiled_em); empty for a model given explicitly
        self.em, self._em_derived = (em, {}) if em is not None else _em_model(cfg)
        self._em_built = self.em
        self.mechanics = PadMechanics(cfg, pad_parameters)
        self.pad1_parameters = pad_parameters[0]
        self.sequence = TestSequence(cfg, self.pads)
        n, m = self.pads, self.circuit.branches
        # State vector layout for the stiff integrator.
        self.slices = {
            "j": slice(0, m), "T": slice(m, m + n),
            "r": slice(m + n, m + 4 * n), "theta": slice(m + 4 * n, m + 7 * n),
            "v": slice(m + 7 * n, m + 10 * n), "omega": slice(m + 10 * n, m + 13 * n),
            "energy": slice(m + 13 * n, m + 13 * n + 3),
        }
        self.size = m + 13 * n + 3
        # The stiff integrator integrates everything but the energy integrals, which it
        # accumulates by Gauss quadrature over each step's dense output (see simulate.py):
        # as ODE states they would have all-zero Jacobian columns that break scipy's
        # finite-difference Jacobian step control.
        self.ode_size = m + 13 * n

    @classmethod
    def from_config(cls, cfg: RigConfig | str | None = None, *, model: str | None = None,
                    pads: int | None = None) -> "Rig":
        """A rig from a configuration (object, path, or None for the default), optionally
        with another EM model or pad count."""
        if not isinstance(cfg, RigConfig):
            cfg = load_config(cfg)
        changes: dict[str, str | int] = {}
        if model is not None:
            changes["electromagnetic.model"] = model
        if pads is not None:
            changes["pads.count"] = int(pads)
        if changes:
            cfg = cfg.with_changes(**changes)
        return cls(cfg)

    # -- state ---------------------------------------------------------------------------
    def initial_state(self) -> RigState:
        return RigState(0.0, self.circuit.initial_branch_currents(),
                        self.circuit.params.initial_C.copy(), self.mechanics.initial_state())

    def pack(self, state: RigState) -> np.ndarray:
        s = self.slices
        y = np.empty(self.size)
        y[s["j"]] = state.branch_current_A
        y[s["T"]] = state.temperature_C
        y[s["r"]] = state.mech.position_m.ravel()
        y[s["theta"]] = state.mech.angles_rad.ravel()
        y[s["v"]] = state.mech.velocity_m_s.ravel()
        y[s["omega"]] = state.mech.angular_velocity_rad_s.ravel()
        y[s["energy"]] = (state.supply_energy_J, state.resistive_loss_J, state.mechanical_work_J)
        return y

    def unpack(self, t_s: float, y: np.ndarray) -> RigState:
        s, n = self.slices, self.pads
        mech = MechanicalState(y[s["r"]].reshape(n, 3).copy(), y[s["theta"]].reshape(n, 3).copy(),
                               y[s["v"]].reshape(n, 3).copy(), y[s["omega"]].reshape(n, 3).copy())
        e = y[s["energy"]]
        return RigState(t_s, y[s["j"]].copy(), y[s["T"]].copy(), mech, float(e[0]), float(e[1]),
                        float(e[2]))

    # -- coupled evaluation --------------------------------------------------------------
    def magnetics(self, state: RigState
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, MagneticState]:
        """Pad currents, face pose and its rate, and the EM model's answer for them."""
        i = self.circuit.pad_currents(state.branch_current_A)
        pose, rate = self.mechanics.face_pose(state.mech)
        return i, pose, rate, self.em.evaluate(i, pose)

    def _power_terms(self, set_voltage_V, j, temperature_C, i, magnetic, rate):
        supply_power, loss = supply_power_and_loss_W(
            self.circuit, set_voltage_V, self.circuit.supply_current(j),
            self.circuit.resistance_ohm(temperature_C), i)
        mech_power = float(np.sum(magnetic.generalized_force * rate))
        return supply_power, loss, mech_power

    def views(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, MechanicalState]:
        """Branch currents, temperatures and mechanical state as views into y (no copies)."""
        s, n = self.slices, self.pads
        mech = MechanicalState(y[s["r"]].reshape(n, 3), y[s["theta"]].reshape(n, 3),
                               y[s["v"]].reshape(n, 3), y[s["omega"]].reshape(n, 3))
        return y[s["j"]], y[s["T"]], mech

    def derivatives(self, t_s: float, y: np.ndarray, set_voltage_V: float,
                    actuator_force_N: np.ndarray | None = None) -> np.ndarray:
        """dy/dt of the packed state; the actuator force comes from the sequence when None."""
        j, temperature, mech = self.views(np.ascontiguousarray(y))
        kinematics = self.mechanics.kinematics(mech)
        pose, rate = kinematics[0], kinematics[1]
        i = self.circuit.pad_currents(j)
        magnetic = self.em.evaluate(i, pose)
        emf = magnetic.motional_emf_V(rate)
        dj, dtemp = self.circuit.derivatives(set_voltage_V, j, temperature,
                                             magnetic.incremental_inductance_H, emf)
        if actuator_force_N is None:
            actuator_force_N = self.sequence.actuator_force(t_s, pose[:, 1], rate[:, 1])
        dr, dtheta, dv, domega = self.mechanics.derivatives(mech, magnetic, actuator_force_N,
                                                            kinematics)
        s = self.slices
        dy = np.empty(y.shape[0])
        dy[s["j"]] = dj
        dy[s["T"]] = dtemp
        dy[s["r"]] = dr.ravel()
        dy[s["theta"]] = dtheta.ravel()
        dy[s["v"]] = dv.ravel()
        dy[s["omega"]] = domega.ravel()
        if y.shape[0] == self.size:
            dy[s["energy"]] = self._power_terms(set_voltage_V, j, temperature, i, magnetic, rate)
        return dy

    def power(self, t_s: float, y: np.ndarray, set_voltage_V: float) -> np.ndarray:
        """(supply power, resistive loss, mechanical power of the field) [W] at a state."""
        j, temperature, mech = self.views(np.ascontiguousarray(y))
        pose, rate = self.mechanics.face_pose(mech)
        i = self.circuit.pad_currents(j)
        magnetic = self.em.evaluate(i, pose)
        return np.array(self._power_terms(set_voltage_V, j, temperature, i, magnetic, rate))

    def jacobian_sparsity(self) -> np.ndarray:
        """Which derivative depends on which state (for the stiff integrator's FD Jacobian),
        over the ODE part of the state (without the energy integrals)."""
        n, s = self.pads, self.slices
        sp = np.zeros((self.ode_size, self.ode_size), dtype=bool)
        index = np.arange(self.ode_size)
        j_rows = index[s["j"]]
        mech_all = np.r_[index[s["r"]], index[s["theta"]], index[s["v"]], index[s["omega"]]]
        coupled = self.circuit.topology == "series" or np.any(self.circuit.mutual_matrix)
        for k in range(n):
            mech_k = np.r_[[s["r"].start + 3 * k + a for a in range(3)],
                           [s["theta"].start + 3 * k + a for a in range(3)],
                           [s["v"].start + 3 * k + a for a in range(3)],
                           [s["omega"].start + 3 * k + a for a in range(3)]]
            current_k = j_rows if self.circuit.topology == "series" else [j_rows[k]]
            temp_k = s["T"].start + k
            # Circuit rows: all currents (common resistance), own pad's pose/rate/temperature.
            if self.circuit.topology == "parallel":
                rows = [j_rows[k]]
                sp[j_rows[k], j_rows] = True
                sp[j_rows[k], np.arange(s["T"].start, s["T"].stop) if coupled else temp_k] = True
                sp[j_rows[k], mech_all if coupled else mech_k] = True
            else:
                rows = list(j_rows)
                sp[np.ix_(rows, mech_k)] = True
                sp[np.ix_(rows, [temp_k])] = True
                sp[np.ix_(rows, j_rows)] = True
            sp[temp_k, current_k] = True
            sp[temp_k, temp_k] = True
            for row in mech_k:
                sp[row, mech_k] = True
                sp[row, current_k] = True
        return sp

    def step(self, state: RigState, dt_s: float, set_voltage_V: float | None = None,
             actuator_force_N: np.ndarray | None = None) -> RigState:
        """One fixed step of the partitioned scheme (circuit and mechanics from the start of the
        step, then EM at the end: see the module docstring)."""
        t = state.t_s
        if set_voltage_V is None:
            set_voltage_V = self.circuit.profile(t)
        magnetic = state.magnetic
        i0, pose, rate, m0 = self.magnetics(state) if magnetic is None else (
            self.circuit.pad_currents(state.branch_current_A),
            *self.mechanics.face_pose(state.mech), magnetic)
        emf = m0.motional_emf_V(rate)
        j, temperature = self.circuit.step(dt_s, set_voltage_V, state.branch_current_A,
                                           state.temperature_C, m0.incremental_inductance_H, emf)
        i = self.circuit.pad_currents(j)
        if actuator_force_N is None:
            actuator_force_N = self.sequence.actuator_force(t, pose[:, 1], rate[:, 1])
        mech = self.mechanics.step(dt_s, state.mech, m0, actuator_force_N)
        supply_power, loss_power, _ = self._power_terms(set_voltage_V, j, state.temperature_C, i,
                                                        m0, rate)
        new = RigState(t + dt_s, j, temperature, mech)
        pose1, rate1 = self.mechanics.face_pose(mech)
        m1 = self.em.evaluate(i, pose1)
        new.magnetic = m1
        new.supply_energy_J = state.supply_energy_J + dt_s * supply_power
        new.resistive_loss_J = state.resistive_loss_J + dt_s * loss_power
        new.mechanical_work_J = state.mechanical_work_J + field_work_J(
            m0.generalized_force, m1.generalized_force, pose, pose1)
        return new

    # -- the summary's figures of the configuration --------------------------------------
    def model_parameters(self) -> dict:
        """The EM model's parameters as the summary reports them."""
        return self.em.describe()

    def steady_current_expected_A(self, supply_voltage_V: float) -> float:
        return float(self.circuit.steady_current_A(supply_voltage_V))

    def compiled_em(self) -> tuple[int, np.ndarray, np.ndarray]:
        """:func:`magbrake_sim.compiled.compiled_em` of the EM model, computed once for the
        rigs that reuse the same build (while ``em`` is the one built; the kernels only read it)."""
        from .compiled import compiled_em
        if self.em is not self._em_built:
            return compiled_em(self.em)
        packed = self._em_derived.get("compiled")
        if packed is None:
            packed = self._em_derived["compiled"] = compiled_em(self.em)
        return packed

    # -- what the controller and the instruments see ------------------------------------
    def observe(self, state: RigState, current_rate_A_s: float = 0.0) -> Observation:
        pose, rate = self.mechanics.face_pose(state.mech)
        return Observation(state.t_s, pose[:, 1], rate[:, 1], self.mechanics.in_contact(state.mech),
                           self.circuit.supply_current(state.branch_current_A), current_rate_A_s)

    def magnetic_energy_J(self, state: RigState, magnetic: MagneticState | None = None) -> float:
        """Field energy of the pads (and their mutual inductance) at ``state``; ``magnetic``:
        the EM model's answer at that state if already at hand."""
        if magnetic is None:
            i, _, _, magnetic = self.magnetics(state)
        else:
            i = self.circuit.pad_currents(state.branch_current_A)
        return float(np.sum(magnetic.energy_J)) + self.circuit.mutual_energy_J(i)
