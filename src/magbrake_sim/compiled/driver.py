"""The Python driver of the compiled integrator: checks, the packed model, the sequence's
transitions between compiled segments, the pad groups and the results."""
from __future__ import annotations

import numpy as np

from ..em.analytic import LumpedModel, TableModel
from ..em.magnetic_circuit import MagneticCircuitModel
from ..errors import ModelError, SolverError
from ..sequence import MODE_FORCE, Observation
from .groups import PadGroups
from .layout import (
    EVENT,
    PAD_COLUMNS,
    PEAK_LOAD,
    PEAK_LOAD_T,
    PEAK_SUPPLY,
    PEAK_SUPPLY_T,
    ROW_PADS,
    ST_EVENTS,
    ST_FACTOR,
    ST_JAC,
    ST_REJECTED,
    ST_RHS,
    ST_ROWS,
    ST_STEPS,
    STATISTICS,
    WATCH_CONTACT,
    WATCH_STEADY,
    WATCH_STEADY_FROM,
    WATCH_STEADY_TOLERANCE,
    model_tuple,
    packed,
    work_arrays,
)
from .rhs import EM_FLUX_MAP, EM_LUMPED, EM_MAGNETIC_CIRCUIT, EM_TABLE
from .segment import observe, segment

__all__ = ["check_supported", "compiled_em", "run_compiled"]

_CHAINED_TRANSITIONS = 8  # sequence transitions applied at one instant, at most
_EM_CODES: dict[type, tuple[int, str]] = {
    MagneticCircuitModel: (EM_MAGNETIC_CIRCUIT, "magnetic_circuit"),
    LumpedModel: (EM_LUMPED, "lumped"), TableModel: (EM_TABLE, "table")}
_EVENT_STEP_S = 1e-5  # the step after a transition, at most (the loads may jump there)
_ROWS_PER_SEGMENT = 4000  # output rows a segment buffers, at most, before it returns


def compiled_em(model) -> tuple[int, np.ndarray, np.ndarray]:
    """(kernel code, packed parameters, tables) of an EM model with a compiled kernel."""
    from ..fem.models import FluxMapModel  # the FEM package, only once a compiled run starts
    codes = {**_EM_CODES, FluxMapModel: (EM_FLUX_MAP, "flux_map")}
    entry = codes.get(type(model))
    if entry is None:
        raise ModelError(f"method 'compiled' needs an EM model with a compiled kernel "
                         f"({', '.join(name for _, name in codes.values())}); "
                         f"'{model.name}' has none: use method 'stiff' or 'fixed'")
    params, tables = model.packed()
    return entry[0], np.ascontiguousarray(params, float), np.ascontiguousarray(tables, float)


def check_supported(rig, voltage, external) -> None:
    """Raise SolverError when the run needs what the compiled integrator does not do."""
    circuit = rig.circuit
    if external is not None or voltage is not circuit.profile:
        raise SolverError("method 'compiled' runs the configured supply profile and test "
                          "sequence only; for external commands use method 'stiff' or 'fixed'")
    if not circuit.diagonal:
        raise SolverError("method 'compiled' supports pads in parallel without mutual "
                          "inductance; for series or coupled pads use method 'stiff'")
    if circuit.profile.table is None:
        raise SolverError("method 'compiled' needs a tabulated supply profile")


def _watch(seq, t_s: float, in_contact: np.ndarray):
    """What may trigger the sequence's next transition (it confirms with probe): the WATCH_*
    array, the per-pad gap thresholds and the contact flags a change is measured from."""
    s = seq.s
    n = seq.pads
    threshold = np.full(n, np.inf)
    watch = np.zeros(4)
    if seq.phase == "contact":
        watch[WATCH_STEADY] = 1.0
        watch[WATCH_STEADY_FROM] = seq.phase_start_s + s.contact_min_s
        watch[WATCH_STEADY_TOLERANCE] = s.steady_current_tolerance_per_s
    elif seq.phase == "pull":
        threshold[seq.mode == MODE_FORCE] = s.detachment_gap_m
    elif seq.phase == "lower":
        watch[WATCH_CONTACT] = 1.0
    return watch, threshold, np.ascontiguousarray(in_contact, dtype=np.bool_)


def _observation(rig, packed_model: tuple, work: tuple, dy: np.ndarray, power: np.ndarray,
                 t_s: float, y: np.ndarray) -> Observation:
    """What the sequence sees at (t, y), as simulate's _observe (the current's rate from the
    RHS), from one compiled RHS: its kinematics and contact loads are the kernels Rig.observe
    runs, so the numbers are the same, without the Python passes over the state."""
    gap, gap_rate, contact = observe(t_s, y, packed_model, work, dy, power)
    j = rig.slices["j"]
    supply_vector = rig.circuit.supply_vector
    return Observation(t_s, gap, gap_rate, contact, float(supply_vector @ y[j]),
                       float(supply_vector @ dy[j]))


def run_compiled(rig, state, t_end, voltage, external, recorder, tracker, stop_when_done,
                 reporter):
    """The compiled counterpart of simulate's _run_stiff (same arguments and results)."""
    from ..simulate import absolute_tolerances
    from . import EXACT_ROWS  # read per run: tests and benchmarks set it on the package
    check_supported(rig, voltage, external)
    sim = rig.cfg.simulation
    seq = rig.sequence
    model = model_tuple(rig, rig.compiled_em())
    atol = absolute_tolerances(rig)
    grouping = sim.group_identical_pads and rig.pads > 1
    full = rig.pack(state)
    y = np.ascontiguousarray(full[:rig.ode_size])
    energy = full[rig.ode_size:].copy()
    t = state.t_s
    h = 0.0
    max_step = max(sim.output_interval_s * 20, 1e-3)
    stats = np.zeros(STATISTICS, np.int64)
    totals = np.zeros(STATISTICS, np.int64)
    peaks = np.array([-np.inf, 0.0, -np.inf, 0.0])  # PEAK_*
    thermal = bool(recorder.thermal)
    columns = len(recorder.columns)
    room = int(max_step / recorder.interval_s) + 2
    rows_capacity = int(min(max((t_end - t) / recorder.interval_s, 1.0),
                            _ROWS_PER_SEGMENT)) + 2 * room
    last_contact = seq.last_contact_s.astype(float).copy()

    # The sequence's observations (the current's rate) from the compiled RHS: the same
    # numbers as Rig.derivatives to rounding, without its Python passes.
    observation = (work_arrays(rig.pads, rig.mechanics.contact_points.shape[1]),
                   np.empty(y.shape[0]), np.empty(3))

    segments = 0
    group_counts = []  # distinct pads integrated, per segment
    while t < t_end - 1e-12 and not (stop_when_done and seq.finished):
        # Transitions due now (scheduled times, conditions already met at a restart).
        seq.last_contact_s[:] = last_contact
        obs = _observation(rig, packed(model), *observation, t, y)
        for _ in range(_CHAINED_TRANSITIONS):  # e.g. dwell of 0 s: dwell, then done at once
            if not seq.probe(obs):
                break
            phase = seq.phase
            seq.update(obs)
            tracker.see_supply(t, obs.supply_current_A,
                               float(seq.actuator_force(t, obs.gap_m, obs.gap_rate_m_s)[0]), phase)
        if stop_when_done and seq.finished:
            break
        last_contact[:] = seq.last_contact_s
        t_bound = min(t_end, seq.next_scheduled_time())
        if t_bound <= t + 1e-12:
            t_bound = t_end
        model = model._replace(sequence=seq.actuator_columns())
        watch, threshold, contact_ref = _watch(seq, t, obs.in_contact)
        groups = PadGroups(model, y, atol, sim.rtol, last_contact, grouping)
        group_counts.append(groups.count)
        y_segment = groups.reduce_state(y)
        last_segment = groups.reduce_pads(last_contact)
        row_columns = groups.row_columns(thermal)
        rows = np.empty((rows_capacity, columns if row_columns is None else
                         ROW_PADS + groups.count * (PAD_COLUMNS + 1 if thermal else PAD_COLUMNS)))
        stats[:] = 0
        try:
            status, t, h, recorder.next_t = segment(
                t, y_segment, t_bound, h, energy, groups.model(model),
                groups.reduce_state(atol), sim.rtol, max_step, watch,
                groups.reduce_pads(threshold), groups.reduce_pads(contact_ref), last_segment,
                recorder.next_t, recorder.interval_s, rows, thermal, peaks, stats, EXACT_ROWS)
        except (RuntimeError, ZeroDivisionError) as exc:
            raise SolverError(f"compiled integrator failed after t = {t:.6g} s: {exc}") from None
        groups.expand_state(y_segment, y)
        last_contact[:] = groups.expand_pads(last_segment)
        totals += stats
        segments += 1
        if stats[ST_ROWS]:
            rows = rows[:stats[ST_ROWS]]
            recorder.rows.append(rows if row_columns is None else rows[:, row_columns])
        if status == EVENT:
            h = min(h, _EVENT_STEP_S)
        if reporter:
            reporter(t, seq.phase)
    seq.last_contact_s[:] = last_contact
    tracker.see_peak(float(peaks[PEAK_SUPPLY]), float(peaks[PEAK_SUPPLY_T]))
    if peaks[PEAK_LOAD] > tracker.peak_load_cell_N:
        tracker.peak_load_cell_N = float(peaks[PEAK_LOAD])
        tracker.t_peak_load_s = float(peaks[PEAK_LOAD_T])
    stats_out = {"integrator": "rosenbrock-w (ode23s), compiled", "steps": int(totals[ST_STEPS]),
                 "rejected_steps": int(totals[ST_REJECTED]),
                 "rhs_evaluations": int(totals[ST_RHS]),
                 "jacobian_evaluations": int(totals[ST_JAC]),
                 "factorizations": int(totals[ST_FACTOR]), "events": int(totals[ST_EVENTS]),
                 "segments": segments,
                 "distinct_pads": max(group_counts) if group_counts else rig.pads}
    return rig.unpack(t, np.concatenate((y, energy))), stats_out
