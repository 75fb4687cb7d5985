"""Run the rig in process: the detachment test (or externally given commands) with the
compiled integrator (default where it applies, see ``_auto_method``), the stiff integrator
(scipy Radau/BDF/LSODA) or the fixed-step partitioned scheme.

>>> from magbrake_sim import simulate
>>> result = simulate(model="lumped", pads=10)          # doctest: +SKIP
>>> result.summary["detachments"], result.timeseries["ammeter_current_A"]   # doctest: +SKIP

Sequence transitions (contact loss, detachment, scheduled phase ends) are located on the stiff
solver's dense output, and the solver restarts at each actuator-mode change, so no step
straddles a discontinuity of the loads.
"""
from __future__ import annotations

import functools
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.integrate import BDF, LSODA, Radau

from .config import RigConfig
from .em import MagneticState
from .errors import MagbrakeError, SolverError
from .rig import Rig, RigState, energy_balance

__all__ = ["simulate", "SimulationResult", "Progress", "run_summary", "timeseries_columns"]

_SOLVERS = {"Radau": Radau, "BDF": BDF, "LSODA": LSODA}
_BISECTIONS = 60  # locate transitions to 1 ns within a step
_PEAK_RESOLUTION_S = 1e-7  # the peak current's time inside a step
_GOLDEN_HIGH = (math.sqrt(5.0) - 1.0) / 2.0
_GOLDEN_LOW = 1.0 - _GOLDEN_HIGH


class Progress:
    """Prints simulated-time progress to stderr at most every ``interval_s`` of wall time."""

    def __init__(self, total_s: float | None, label: str = "simulate", interval_s: float = 1.0,
                 stream=None) -> None:
        # total_s None: the run ends with the test sequence, whose length is not known ahead.
        self.total_s, self.label, self.interval_s = total_s, label, interval_s
        self.stream = stream if stream is not None else sys.stderr
        self._last = time.perf_counter()
        self._start = self._last

    def __call__(self, t_s: float, phase: str = "") -> None:
        now = time.perf_counter()
        if now - self._last >= self.interval_s:
            self._last = now
            of = (f" of {self.total_s:.3f} s ({min(t_s / self.total_s, 1.0):4.0%})"
                  if self.total_s else "")
            print(f"{self.label}: t = {t_s:.3f} s{of}, {phase or 'running'} "
                  f"[{now - self._start:.1f} s wall]", file=self.stream, flush=True)


@dataclass
class SimulationResult:
    """Time series (columns of timeseries.csv) and the summary (summary.json)."""

    timeseries: dict[str, np.ndarray]
    summary: dict[str, Any]
    rig: Rig = field(repr=False)
    final_state: RigState = field(repr=False)

    def write(self, out_dir, *, plot: bool = True) -> dict[str, str]:
        from .outputs import write_outputs
        return write_outputs(self, out_dir, plot=plot)


@functools.lru_cache(maxsize=8)
def timeseries_columns(n: int, thermal: bool) -> tuple[str, ...]:
    """The timeseries columns for n pads (see the README), in-process and in the graph's
    recorder."""
    columns = ["t_s", "supply_voltage_V", "ammeter_current_A", "load_cell_N", "gap_m"]
    for k in range(1, n + 1):
        columns += [f"pad{k}_current_A", f"pad{k}_gap_m", f"pad{k}_em_force_N",
                    f"pad{k}_contact_force_N", f"pad{k}_load_cell_N"]
    if thermal:
        columns += [f"pad{k}_temperature_C" for k in range(1, n + 1)]
    return tuple(columns)


class _Recorder:
    """Samples the rig on a uniform output grid."""

    def __init__(self, rig: Rig, interval_s: float) -> None:
        self.rig = rig
        self.interval_s = interval_s
        self.next_t = 0.0
        self.rows: list[np.ndarray] = []
        self.thermal = bool(np.any(rig.circuit.params.thermal_enabled))
        self.columns = list(timeseries_columns(rig.pads, self.thermal))

    def sample(self, state: RigState, voltage_V: float,
               actuator_N: np.ndarray | None) -> MagneticState:
        """Appends the row at ``state``; returns the EM model's answer there."""
        rig = self.rig
        mechanics = rig.mechanics
        # One kinematics pass for both the EM model's pose and the contact loads.
        pose, rate, arms, point_velocity, _ = mechanics.kinematics(state.mech)
        i = rig.circuit.pad_currents(state.branch_current_A)
        magnetic = rig.em.evaluate(i, pose)
        if actuator_N is None:
            actuator_N = rig.sequence.actuator_force(state.t_s, pose[:, 1], rate[:, 1])
        contact = mechanics.contact_loads(state.mech, arms, point_velocity)[0]
        supply = rig.circuit.supply_current(state.branch_current_A)
        n = rig.pads
        row = np.empty(len(self.columns))
        row[:5] = (state.t_s, rig.circuit.effective_supply_voltage(voltage_V, supply), supply,
                   actuator_N[0], pose[0, 1])
        # Per pad: current, gap, EM force, contact force, load cell (see timeseries_columns).
        row[5:5 + 5 * n].reshape(n, 5).T[:] = (i, pose[:, 1], magnetic.force_N[:, 1],
                                               contact[:, 1], actuator_N)
        if self.thermal:
            row[5 + 5 * n:] = state.temperature_C
        self.rows.append(row)
        return magnetic

    def due(self, t_s: float) -> bool:
        return t_s >= self.next_t - 1e-12

    def advance(self) -> None:
        self.next_t += self.interval_s

    def table(self) -> dict[str, np.ndarray]:
        # Rows are single samples or blocks of them (the compiled integrator's).
        data = np.vstack(self.rows) if self.rows else np.zeros((0, len(self.columns)))
        # data.T's rows: the columns of data (views)
        return dict(zip(self.columns, data.T, strict=True))


def simulate(cfg: RigConfig | str | None = None, *, model: str | None = None,
             pads: int | None = None, duration_s: float | None = None,
             method: str | None = None, supply_voltage_V: Callable[[float], float] | None = None,
             actuator_force_N: Callable[[float], np.ndarray] | None = None,
             initial_state: RigState | None = None,
             progress: bool | Callable[[float, str], None] = False) -> SimulationResult:
    """Simulate the rig described by ``cfg`` (object, path or None for the default).

    ``supply_voltage_V(t)`` and ``actuator_force_N(t) -> (n,)`` replace the configured supply
    profile and the test sequence (e.g. to replay a recording's commands). ``duration_s``
    defaults to the end of the test sequence (bounded by simulation.max_duration_s).
    ``initial_state`` (e.g. a previous result's ``final_state``) starts the run from it, with
    time counted from its ``t_s``. ``method`` (default ``simulation.method``): ``auto``
    (compiled where it applies, else stiff; the summary's ``method`` says which ran and
    ``method_fallback`` why compiled did not), ``compiled``, ``stiff`` or ``fixed``.
    """
    wall_start = time.perf_counter()
    rig = Rig.from_config(cfg, model=model, pads=pads)
    cfg = rig.cfg
    sim = cfg.simulation
    if actuator_force_N is not None:
        rig.sequence.phase = "done"
    voltage = supply_voltage_V or rig.circuit.profile
    external = actuator_force_N
    method = method or sim.method
    fallback = None
    if method == "auto":
        method, fallback = _auto_method(rig, voltage, external)
    t_end = duration_s or sim.duration_s or sim.max_duration_s
    stop_when_done = duration_s is None and sim.duration_s is None and external is None
    reporter = progress if callable(progress) else (
        Progress(None if stop_when_done else t_end) if progress else None)
    recorder = _Recorder(rig, sim.output_interval_s)
    tracker = _Tracker(rig)
    state = rig.initial_state() if initial_state is None else initial_state.copy()
    state.magnetic = None
    t_start, magnetic_energy_start = state.t_s, rig.magnetic_energy_J(state)
    energy_start = (state.supply_energy_J, state.resistive_loss_J, state.mechanical_work_J)
    if state.t_s:
        recorder.next_t = state.t_s
        rig.sequence.phase_start_s = state.t_s
        t_end += state.t_s
    if method == "fixed":
        state, stats = _run_fixed(rig, state, t_end, voltage, external, recorder, tracker,
                                  stop_when_done, reporter)
    elif method == "stiff":
        state, stats = _run_stiff(rig, state, t_end, voltage, external, recorder, tracker,
                                  stop_when_done, reporter)
    elif method == "compiled":
        from .compiled import run_compiled
        state, stats = run_compiled(rig, state, t_end, voltage, external, recorder, tracker,
                                    stop_when_done, reporter)
    else:
        raise SolverError(f"unknown integration method '{method}' (available: auto, stiff, "
                          f"fixed, compiled)")
    magnetic = recorder.sample(state, voltage(state.t_s), None if external is None else
                               np.asarray(external(state.t_s), float))
    wall = time.perf_counter() - wall_start
    summary = _summary(rig, state, tracker, stats, wall, method, voltage, t_start,
                       magnetic_energy_start, energy_start, magnetic)
    if fallback is not None:
        summary["method_fallback"] = fallback
    return SimulationResult(recorder.table(), summary, rig, state)


def _auto_method(rig: Rig, voltage, external) -> tuple[str, str | None]:
    """Method ``auto``: ``compiled`` where it applies (an EM model with a compiled kernel, the
    configured supply profile and test sequence, parallel pads without mutual inductance),
    else ``stiff`` and the reason compiled does not apply."""
    from .compiled import check_supported, compiled_em
    try:
        check_supported(rig, voltage, external)
        compiled_em(rig.em)
    except MagbrakeError as exc:
        return "stiff", str(exc)
    return "compiled", None


class _Tracker:
    """Peak current, steady current at the end of the first contact phase."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.peak_current_A = -math.inf
        self.t_peak_s = 0.0
        self.steady_current_A: float | None = None
        self.peak_load_cell_N = -math.inf
        self.t_peak_load_s = 0.0

    def see(self, state: RigState, load_cell_N: float, phase_before: str) -> None:
        self.see_supply(state.t_s, self.rig.circuit.supply_current(state.branch_current_A),
                        load_cell_N, phase_before)

    def see_supply(self, t_s: float, supply_current_A: float, load_cell_N: float,
                   phase_before: str) -> None:
        """:meth:`see` with the supply (ammeter) current at hand instead of the state."""
        if supply_current_A > self.peak_current_A:
            self.peak_current_A, self.t_peak_s = supply_current_A, t_s
        if load_cell_N > self.peak_load_cell_N:
            self.peak_load_cell_N, self.t_peak_load_s = load_cell_N, t_s
        if self.steady_current_A is None and phase_before == "contact" and \
                self.rig.sequence.phase != "contact":
            self.steady_current_A = supply_current_A

    def see_peak(self, supply_current_A: float, t_s: float) -> None:
        if supply_current_A > self.peak_current_A:
            self.peak_current_A, self.t_peak_s = supply_current_A, t_s

    def see_peak_inside(self, supply_current, t0_s: float, t1_s: float) -> None:
        """A maximum of the supply current strictly inside a step, located on its dense output
        by golden-section search (step ends alone quantise the peak time by the step)."""
        width = t1_s - t0_s
        a, b = t0_s + _GOLDEN_LOW * width, t0_s + _GOLDEN_HIGH * width
        fa, fb = supply_current(a), supply_current(b)
        if max(fa, fb) <= max(supply_current(t0_s), supply_current(t1_s)):
            return  # no interior maximum (monotone or minimum inside the step)
        lo, hi = t0_s, t1_s
        while hi - lo > _PEAK_RESOLUTION_S:
            if fa >= fb:
                hi, b, fb = b, a, fa
                a = lo + _GOLDEN_LOW * (hi - lo)
                fa = supply_current(a)
            else:
                lo, a, fa = a, b, fb
                b = lo + _GOLDEN_HIGH * (hi - lo)
                fb = supply_current(b)
        self.see_peak(max(fa, fb), a if fa >= fb else b)


def _voltage_and_force(rig: Rig, t: float, voltage, external):
    return voltage(t), (None if external is None else np.asarray(external(t), float))


def _run_fixed(rig, state, t_end, voltage, external, recorder, tracker, stop_when_done, reporter):
    dt = rig.cfg.simulation.fixed_step_s
    steps = 0
    supply_prev = rig.circuit.supply_current(state.branch_current_A)
    while state.t_s < t_end - 1e-12 and not (stop_when_done and rig.sequence.finished):
        v, force = _voltage_and_force(rig, state.t_s, voltage, external)
        if recorder.due(state.t_s):
            recorder.sample(state, v, force)
            recorder.advance()
        phase = rig.sequence.phase
        state = rig.step(state, dt, v, force)
        steps += 1
        supply = rig.circuit.supply_current(state.branch_current_A)
        obs = rig.observe(state, (supply - supply_prev) / dt)
        supply_prev = supply
        load = float(force[0]) if force is not None else float(
            rig.sequence.actuator_force(state.t_s, obs.gap_m, obs.gap_rate_m_s)[0])
        if external is None:
            rig.sequence.update(obs)
        tracker.see(state, load, phase)
        if reporter:
            reporter(state.t_s, rig.sequence.phase)
    return state, {"integrator": "fixed", "steps": steps, "fixed_step_s": dt}


def absolute_tolerances(rig: Rig) -> np.ndarray:
    """Per-state absolute tolerances of the adaptive integrators (stiff and compiled)."""
    sim, s = rig.cfg.simulation, rig.slices
    atol = np.empty(rig.ode_size)
    atol[s["j"]] = sim.atol_current_A
    atol[s["T"]] = 1e-4  # K
    atol[s["r"]] = sim.atol_position_m
    atol[s["theta"]] = sim.atol_position_m  # rad, ~ position over a 1 m arm
    atol[s["v"]] = sim.atol_position_m * 1e3
    atol[s["omega"]] = sim.atol_position_m * 1e3
    return atol


def _run_stiff(rig, state, t_end, voltage, external, recorder, tracker, stop_when_done, reporter):
    sim = rig.cfg.simulation
    solver_class = _SOLVERS[sim.stiff_solver]
    s = rig.slices
    atol = absolute_tolerances(rig)
    jacobian = _GroupedJacobian(rig.jacobian_sparsity(), atol)
    stats = {"integrator": sim.stiff_solver, "steps": 0, "rhs_evaluations": 0,
             "jacobian_evaluations": 0, "restarts": 0}
    full = rig.pack(state)
    y = full[:rig.ode_size].copy()
    energy = full[rig.ode_size:].copy()
    t = state.t_s
    force_fn = None if external is None else (lambda tt: np.asarray(external(tt), float))

    def rhs(tt, yy):
        return rig.derivatives(tt, yy, voltage(tt), None if force_fn is None else force_fn(tt))

    in_contact = rig.mechanics.in_contact(state.mech)
    while t < t_end - 1e-12 and not (stop_when_done and rig.sequence.finished):
        t_bound = min(t_end, rig.sequence.next_scheduled_time()) if external is None else t_end
        if t_bound <= t + 1e-12:
            t_bound = t_end
        kwargs = {"jac": jacobian.bind(rhs)} if solver_class is not LSODA else {}
        solver = solver_class(rhs, t, y, t_bound, rtol=sim.rtol, atol=atol,
                              max_step=max(sim.output_interval_s * 20, 1e-3), **kwargs)
        stats["restarts"] += 1
        restart = False
        while solver.status == "running" and not restart:
            t_old = solver.t
            message = solver.step()
            if solver.status == "failed":
                raise SolverError(f"{sim.stiff_solver} failed at t = {t_old:.6g} s: {message}")
            stats["steps"] += 1
            dense = solver.dense_output()
            t_new, y_new = solver.t, solver.y
            if external is None:
                obs = _observe(rig, rhs, t_new, y_new)
                if rig.sequence.probe(obs):
                    # Locate the transition inside the step and restart exactly there.
                    t_new = _locate(
                        lambda tt, dense=dense: rig.sequence.probe(_observe(rig, rhs, tt,
                                                                            dense(tt))),
                        t_old, t_new)
                    y_new = dense(t_new)
                    restart = True
            _record_until(recorder, rig, dense, t_new, energy, voltage, external)
            energy += _step_energy(rig, dense, t_old, t_new, voltage)
            mech_new = rig.views(y_new)[2]
            now_contact = rig.mechanics.in_contact(mech_new)
            for k in np.nonzero(in_contact & ~now_contact)[0]:
                rig.sequence.last_contact_s[k] = _locate(
                    lambda tt, dense=dense, k=k: not rig.mechanics.in_contact(
                        rig.views(dense(tt))[2])[k],
                    t_old, t_new)
            in_contact = now_contact
            phase = rig.sequence.phase
            if external is not None or restart:  # else the probe's observation is this one
                obs = _observe(rig, rhs, t_new, y_new)
            if external is None:
                rig.sequence.update(obs)
            load = float(force_fn(t_new)[0] if force_fn is not None  # external commands
                         else rig.sequence.actuator_force(t_new, obs.gap_m, obs.gap_rate_m_s)[0])
            tracker.see(rig.unpack(t_new, np.r_[y_new, energy]), load, phase)
            supply_vector, j_slice = rig.circuit.supply_vector, s["j"]
            tracker.see_peak_inside(
                lambda tt, c=supply_vector, j=j_slice, dense=dense: float(c @ dense(tt)[j]),
                t_old, t_new)
            if reporter:
                reporter(t_new, rig.sequence.phase)
            if restart:
                t, y = t_new, y_new.copy()
        stats["rhs_evaluations"] += solver.nfev
        stats["jacobian_evaluations"] += getattr(solver, "njev", 0)
        if not restart:
            t, y = solver.t, solver.y
    return rig.unpack(t, np.r_[y, energy]), stats


_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(3)


def _step_energy(rig: Rig, dense, t0: float, t1: float, voltage) -> np.ndarray:
    """∫ power dt over one step: 3-point Gauss-Legendre on the dense output."""
    half, mid = 0.5 * (t1 - t0), 0.5 * (t0 + t1)
    total = np.zeros(3)
    for x, w in zip(_GAUSS_NODES, _GAUSS_WEIGHTS, strict=True):
        tt = mid + half * x
        total += w * rig.power(tt, dense(tt), voltage(tt))
    return half * total


class _GroupedJacobian:
    """Finite-difference Jacobian with structurally orthogonal column groups (one RHS call per
    group) and a fixed relative step. scipy's own adaptive-step version grows its step without
    bound for columns with no influence (a pad's x and z in the normal problem) and overflows.
    """

    def __init__(self, sparsity: np.ndarray, scale: np.ndarray) -> None:
        from scipy.sparse import csc_matrix
        self.sparsity = csc_matrix(sparsity)
        self.scale = scale
        groups: list[list[int]] = []
        rows_of_group: list[np.ndarray] = []
        size = sparsity.shape[0]
        for col in range(size):
            rows = sparsity[:, col]
            for g, used in enumerate(rows_of_group):
                if not np.any(used & rows):
                    groups[g].append(col)
                    rows_of_group[g] = used | rows
                    break
            else:
                groups.append([col])
                rows_of_group.append(rows.copy())
        self.groups = [np.array(g) for g in groups]
        self.rows, self.cols = np.nonzero(sparsity)
        self.group_of_col = np.empty(size, dtype=int)
        for g, cols in enumerate(self.groups):
            self.group_of_col[cols] = g
        self.evaluations = 0

    def bind(self, rhs):
        from scipy.sparse import csc_matrix
        size = self.sparsity.shape[0]

        def jac(t, y):
            f0 = rhs(t, y)
            step = np.sqrt(np.finfo(float).eps) * np.maximum(np.abs(y), self.scale * 1e3)
            diffs = np.empty((len(self.groups), size))
            for g, cols in enumerate(self.groups):
                yy = y.copy()
                yy[cols] += step[cols]
                diffs[g] = rhs(t, yy) - f0
            self.evaluations += 1
            values = diffs[self.group_of_col[self.cols], self.rows] / step[self.cols]
            return csc_matrix((values, (self.rows, self.cols)), shape=(size, size))
        return jac


def _locate(condition, t0: float, t1: float) -> float:
    """Earliest time in (t0, t1] at which ``condition(t)`` holds (true at t1), by bisection
    to 1 ns on the step's dense output."""
    lo, hi = t0, t1
    for _ in range(_BISECTIONS):
        if hi - lo < 1e-9:
            break
        mid = 0.5 * (lo + hi)
        if condition(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _observe(rig: Rig, rhs, t_s: float, y: np.ndarray):
    """What the sequence sees at (t, y), with the ammeter current's rate from the RHS."""
    dy = rhs(t_s, y)
    rate = float(rig.circuit.supply_vector @ dy[rig.slices["j"]])
    return rig.observe(rig.unpack(t_s, np.r_[y, np.zeros(3)]), rate)


def _record_until(recorder, rig: Rig, dense, t_end: float, energy, voltage, external) -> None:
    """Output samples on the uniform grid up to t_end, from the step's dense output."""
    while recorder.next_t <= t_end + 1e-12:
        ts = recorder.next_t
        v, f = _voltage_and_force(rig, ts, voltage, external)
        recorder.sample(rig.unpack(ts, np.r_[dense(ts), energy]), v, f)
        recorder.advance()


def run_parameters(cfg: RigConfig, supply_voltage_V: float, pad=None) -> dict[str, float]:
    """The summary's ``parameters``: the rig's electrical figures (pad 1's for per-pad ones;
    ``pad``: pad 1's parameters if already at hand, e.g. ``Rig.pad1_parameters``)."""
    pad = cfg.pad_parameters()[0] if pad is None else pad
    return {"supply_voltage_V": supply_voltage_V, "pad_resistance_ohm": pad.resistance_ohm,
            "ammeter_resistance_ohm": cfg.circuit.ammeter_resistance_ohm,
            "supply_resistance_ohm": cfg.circuit.supply_resistance_ohm, "turns": pad.turns}


def _summary(rig: Rig, state: RigState, tracker: _Tracker, stats, wall_s, method, voltage,
             t_start, magnetic_energy_start, energy_start, magnetic=None):
    cfg = rig.cfg
    seq = rig.sequence
    return run_summary(
        cfg, model=rig.em.name, pads=rig.pads, topology=rig.circuit.topology, method=method,
        parameters=run_parameters(cfg, voltage(0.0), rig.pad1_parameters),
        model_parameters=rig.model_parameters(), sim_time_s=state.t_s - t_start,
        wall_time_s=wall_s, steady_current_A=tracker.steady_current_A,
        steady_current_expected_A=rig.steady_current_expected_A(voltage(0.0)),
        peak_current=(tracker.peak_current_A, tracker.t_peak_s),
        peak_load=(tracker.peak_load_cell_N, tracker.t_peak_load_s),
        pad_detachments=[vars(d) for d in seq.detachments],
        phases=[{"t_s": t, "phase": p} for t, p in seq.phase_log],
        energy=(state.supply_energy_J - energy_start[0],
                state.resistive_loss_J - energy_start[1],
                rig.magnetic_energy_J(state, magnetic) - magnetic_energy_start,
                state.mechanical_work_J - energy_start[2]),
        extra={"integrator": stats})


def run_summary(cfg: RigConfig, *, model: str, pads: int, topology: str, method: str,
                parameters: dict[str, float], model_parameters: dict[str, Any],
                sim_time_s: float, wall_time_s: float, steady_current_A: float | None,
                steady_current_expected_A: float, peak_current: tuple[float, float],
                peak_load: tuple[float, float], pad_detachments: list[dict[str, Any]],
                phases: list[dict[str, Any]], energy: tuple[float, float, float, float],
                extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """A run's summary (summary.json), in-process or from the ROS graph's recorder. Peaks are
    (value, time); ``pad_detachments`` dicts with pad, cycle, t_s, load_cell_N; ``energy``
    the run's supply energy, resistive loss, change of magnetic energy and mechanical work
    [J]; ``extra`` is appended (the integrator's statistics, the graph's ticks)."""
    return {
        "model": model,
        "pads": pads,
        "topology": topology,
        "method": method,
        "parameters": parameters,
        "model_parameters": model_parameters,
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
        "time_ratio": wall_time_s / sim_time_s if sim_time_s > 0 else None,
        "steady_current_A": steady_current_A,
        "steady_current_expected_A": steady_current_expected_A,
        "peak_current_A": peak_current[0],
        "t_peak_current_s": peak_current[1],
        "detachments": [{"t_s": d["t_s"], "load_cell_N": d["load_cell_N"]}
                        for d in pad_detachments if d["pad"] == 1],
        "pad_detachments": pad_detachments,
        "peak_load_cell_N": peak_load[0],
        "t_peak_load_cell_s": peak_load[1],
        "phases": phases,
        "energy_balance": energy_balance(*energy),
        **(extra or {}),
    }
