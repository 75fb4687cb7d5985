"""A compiled segment: adaptive steps from t towards a bound, stopping at the first watched
event, with the energies, the peaks, the contact-loss instants and the output rows of every
accepted step (one small helper each).

The helpers called at every step are inlined into the step loop (``advance``), which runs
without reference counting: a call of a compiled function passes every array of the model and
the workspace it takes as separate arguments, which costs more than the helpers' own work, and
numba's counting would add a pair of atomic operations per array and call."""
from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..em.magnetic_circuit import GUESS_COLUMNS
from ..kernels import contact_loads, kinematics
from .layout import (
    CONTINUE,
    EM_INDUCTANCE,
    EVENT,
    LS_ANGLES,
    LS_OMEGA,
    LS_POSITION,
    LS_VELOCITY,
    NL,
    PEAK_LOAD,
    PEAK_LOAD_T,
    PEAK_SUPPLY,
    PEAK_SUPPLY_T,
    REACHED,
    REDUCED,
    ST_EVENTS,
    ST_REJECTED,
    ST_RHS,
    ST_ROWS,
    ST_STEPS,
    VALUES,
    WATCH_CONTACT,
    WATCH_STEADY,
    WATCH_STEADY_FROM,
    WATCH_STEADY_TOLERANCE,
    Workspace,
    index_map,
    unpacked,
    workspace,
)
from .linalg import D
from .rhs import EM_TABLE, copy1, copy2, jacobian, loads, rhs, time_derivative
from .rows import contact_heights, no_contact_switch, row_values, sample, sample_interpolated
from .step import dense_weights, interpolate, step

__all__ = ["EVENT_RESOLUTION_S", "observe", "segment"]

EVENT_RESOLUTION_S = 1e-9  # transitions and contact losses are located to this
_MAX_STEPS_PER_CALL = 200000
_REJECTION_JACOBIAN_AGE = 4  # accepted steps before a rejection refreshes the Jacobian
_JACOBIAN_MAX_AGE = 40  # accepted steps before a fresh Jacobian (it is a W-method: any J works)
_FIRST_STEP_S = 1e-5  # when the caller has no step size yet
_MIN_STEP_S = 1e-14


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def in_contact(normal, out):
    """Per pad: whether any of its contact points carries a normal force."""
    for k in range(normal.shape[0]):
        c = False
        for p in range(normal.shape[1]):
            if normal[k, p] > 0.0:
                c = True
        out[k] = c


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def pad_in_contact_at(y0, k1, k2, h, s, model, ws, p):
    """Whether pad p is in contact at t0 + s h on the step's dense output, evaluating pad p
    only (a contact-loss search per pad then costs O(1), not O(n))."""
    n = ws.pose.shape[0]
    a, b = dense_weights(s)
    for c in range(3):
        i = LS_POSITION * n + 3 * p + c
        ws.position[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
        i = LS_ANGLES * n + 3 * p + c
        ws.angles[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
        i = LS_VELOCITY * n + 3 * p + c
        ws.velocity[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
        i = LS_OMEGA * n + 3 * p + c
        ws.omega[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
    q = slice(p, p + 1)
    kinematics(ws.position[q], ws.angles[q], ws.velocity[q], ws.omega[q], model.com_offset[q],
               model.contact_points[q], ws.pose[q], ws.pose_rate[q], ws.arms[q],
               ws.point_velocity[q], ws.rotation[q])
    contact_loads(ws.position[q], ws.arms[q], ws.point_velocity[q],
                  model.contact_stiffness_N_per_m,
                  model.contact_damping_N_s_per_m, model.friction_speed,
                  model.friction_coefficient, ws.contact_force[q], ws.contact_moment[q],
                  ws.normal[q])
    for c in range(ws.normal.shape[1]):
        if ws.normal[p, c] > 0.0:
            return True
    return False


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def watched(t, y, dy, ws, watch, gap_threshold, contact_ref, contact_now, multiplicity):
    """Whether a watched observable (WATCH_*) is set at a state whose RHS has just been
    evaluated."""
    pose = ws.pose
    n = pose.shape[0]
    for k in range(n):
        if pose[k, 1] > gap_threshold[k]:
            return True
    if watch[WATCH_CONTACT] > 0.5:
        in_contact(ws.normal, contact_now)
        for k in range(n):
            if contact_now[k] != contact_ref[k]:
                return True
    if watch[WATCH_STEADY] > 0.5 and t >= watch[WATCH_STEADY_FROM] - 1e-12:
        supply = 0.0
        rate = 0.0
        for k in range(n):
            supply += multiplicity[k] * y[k]
            rate += multiplicity[k] * dy[k]
        if abs(rate) <= watch[WATCH_STEADY_TOLERANCE] * max(abs(supply), 1e-9):
            return True
    return False


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def locate_event(t, y, k1, k2, h, model, ws, fs, power, yprobe, watch, gap_threshold,
                 contact_ref, contact_tmp, stats):
    """The first fraction of the step (to EVENT_RESOLUTION_S) at which a watched observable is
    set, by bisection on the dense output."""
    lo, hi = 0.0, 1.0
    while (hi - lo) * h > EVENT_RESOLUTION_S:
        mid = 0.5 * (lo + hi)
        interpolate(y, k1, k2, h, mid, yprobe)
        rhs(t + mid * h, yprobe, np.nan, model, ws, fs, power)
        stats[ST_RHS] += 1
        if watched(t + mid * h, yprobe, fs, ws, watch, gap_threshold, contact_ref, contact_tmp,
                   model.multiplicity):
            hi = mid
        else:
            lo = mid
    return hi


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def accumulate_energy(energy, power_start, power, h):
    """Energies: trapezoidal rule on the accepted states (both powers are by-products)."""
    for q in range(3):
        energy[q] += 0.5 * h * (power_start[q] + power[q])
        power_start[q] = power[q]


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def record_step_end(ws, contact_now, inductance_end, values_end, heights_end, pattern_start,
                    pattern_end):
    """What the next step and the rows need from the step end that ws describes; returns
    whether a contact point touched or lifted (the loads have a kink in the step)."""
    in_contact(ws.normal, contact_now)
    n = contact_now.shape[0]
    for p in range(n):
        inductance_end[p] = ws.em_out[p, EM_INDUCTANCE]  # for ∂f/∂t at the next step's start
    row_values(ws, values_end)
    contact_heights(ws, heights_end)
    kink = False
    for p in range(n):
        for c in range(pattern_end.shape[1]):
            pattern_end[p, c] = ws.normal[p, c] > 0.0
            if pattern_end[p, c] != pattern_start[p, c]:
                kink = True
    return kink


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def track_peaks(peaks, t, h, y, ynew, k1, k2, multiplicity, load_end):
    """Peak supply current at the step end and inside it (the dense output is quadratic in
    s, so its maximum is explicit), peak pad-1 load cell at the step end."""
    t_new = t + h
    n = multiplicity.shape[0]
    supply = 0.0
    for p in range(n):
        supply += multiplicity[p] * ynew[p]
    if supply > peaks[PEAK_SUPPLY]:
        peaks[PEAK_SUPPLY], peaks[PEAK_SUPPLY_T] = supply, t_new
    c1, c2, supply0 = 0.0, 0.0, 0.0
    for p in range(n):
        c1 += multiplicity[p] * k1[p]
        c2 += multiplicity[p] * k2[p]
        supply0 += multiplicity[p] * y[p]
    if c1 != c2:
        s_max = (c1 - 2.0 * D * c2) / (2.0 * (c1 - c2))
        if 0.0 < s_max < 1.0:
            inside = (supply0
                      + h * ((s_max - s_max * s_max) * c1
                             + (s_max * s_max - 2.0 * D * s_max) * c2) / (1.0 - 2.0 * D))
            if inside > peaks[PEAK_SUPPLY]:
                peaks[PEAK_SUPPLY], peaks[PEAK_SUPPLY_T] = inside, t + s_max * h
    if load_end > peaks[PEAK_LOAD]:
        peaks[PEAK_LOAD], peaks[PEAK_LOAD_T] = load_end, t_new


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def locate_contact_losses(t, h, y, k1, k2, model, ws, contact_prev, contact_now, last_contact):
    """Each pad's last instant in contact (the detachment time): the step end while in contact,
    the bisected instant on the dense output where it lost contact in the step. Returns
    whether any pad's contact changed (the Jacobian is then stale)."""
    changed = False
    for p in range(contact_now.shape[0]):
        if contact_now[p] != contact_prev[p]:
            changed = True
        if contact_now[p]:
            last_contact[p] = t + h
        elif contact_prev[p]:
            lo, hi = 0.0, 1.0
            while (hi - lo) * h > EVENT_RESOLUTION_S:
                mid = 0.5 * (lo + hi)
                if pad_in_contact_at(y, k1, k2, h, mid, model, ws, p):
                    lo = mid
                else:
                    hi = mid
            last_contact[p] = t + lo * h
    return changed


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def write_rows(t, h, y, k1, k2, yprobe, model, ws, rows, row_count, next_output_t,
               output_interval, thermal, peaks, stats, exact_rows, kink, guess_saved, nodes,
               values_start, values_mid, values_end, heights_start, heights_mid, heights_end):
    """The output rows due in the step; returns (row count, next output time).

    In a step holding two rows or more, with no contact point touching or lifting in it, the
    rows' row_values columns come from the quadratic through their exact values at the step
    start, one evaluation at the dense output's midpoint and the step end; currents and
    temperatures from the dense output. Otherwise, for the table model (its C1 PCHIP L(y) puts
    kinks in the force), and with ``exact_rows``, every row is an exact evaluation on the dense
    output. test_compiled.py bounds interpolated against exact rows."""
    t_new = t + h
    due = 0
    if next_output_t <= t_new + 1e-12:
        due = int((t_new + 1e-12 - next_output_t) / output_interval) + 1
    # The rows must not steer the integration: keep the EM warm start of the step end (else
    # the two row modes' trajectories drift apart by the EM solver's tolerance).
    copy2(guess_saved, ws.em_guess)
    quadratic = False
    if due >= 2 and not exact_rows and not kink and model.em_code != EM_TABLE:
        interpolate(y, k1, k2, h, 0.5, yprobe)
        loads(t + 0.5 * h, yprobe, model, ws)
        row_values(ws, values_mid)
        contact_heights(ws, heights_mid)
        stats[ST_RHS] += 1
        nodes[0], nodes[1], nodes[2] = t, t + 0.5 * h, t_new
        quadratic = no_contact_switch(heights_start, heights_mid, heights_end, ws.normal)
    while next_output_t <= t_new + 1e-12:
        if quadratic:
            supply, load = sample_interpolated(
                next_output_t, (next_output_t - t) / h, y, k1, k2, h, nodes, values_start,
                values_mid, values_end, model, rows[row_count], thermal)
        else:
            interpolate(y, k1, k2, h, (next_output_t - t) / h, yprobe)
            supply, load = sample(next_output_t, yprobe, model, ws, rows[row_count], thermal)
            stats[ST_RHS] += 1
        if supply > peaks[PEAK_SUPPLY]:
            peaks[PEAK_SUPPLY], peaks[PEAK_SUPPLY_T] = supply, next_output_t
        if load > peaks[PEAK_LOAD]:
            peaks[PEAK_LOAD], peaks[PEAK_LOAD_T] = load, next_output_t
        row_count += 1
        next_output_t += output_interval
    copy2(ws.em_guess, guess_saved)
    return row_count, next_output_t


@numba.njit(cache=True, error_model="numpy")
def observe(t, y, packed_model, work, dy, power):
    """What the sequence sees at (t, y), from one RHS: (gap, its rate, in contact) per pad;
    dy and power as rhs. ``packed_model``: layout.packed; ``work``: layout.work_arrays (its EM
    warm start carries over from call to call)."""
    ws = Workspace(*work)
    rhs(t, y, np.nan, unpacked(packed_model), ws, dy, power)
    contact = np.empty(ws.pose.shape[0], np.bool_)
    in_contact(ws.normal, contact)
    return ws.pose[:, 1].copy(), ws.pose_rate[:, 1].copy(), contact


class SegmentArrays(NamedTuple):
    """segment's work arrays for m states of n pads with k contact points each."""

    f0: np.ndarray  # (m,) f at the step start
    dfdt: np.ndarray  # (m,) ∂f/∂t there
    fs: np.ndarray  # (m,) scratch right-hand side
    scratch: np.ndarray  # (m,) scratch state (the Jacobian's perturbations)
    k1: np.ndarray  # (m,) the step's stages (step.step)
    k2: np.ndarray
    k3: np.ndarray  # (m,) and its error estimate
    y1: np.ndarray
    f1: np.ndarray
    ynew: np.ndarray  # (m,) the step's end
    f2: np.ndarray  # (m,) f there
    yprobe: np.ndarray  # (m,) a state on the dense output
    jac: np.ndarray  # (n, NL, NL) per-pad Jacobian blocks
    coupling: np.ndarray  # (n,) their rank-1 coupling
    lu: np.ndarray  # (n, NL, NL) linalg.factor's LU
    piv: np.ndarray  # (n, NL) its pivots
    z: np.ndarray  # (m,) its Sherman–Morrison vector
    state_index: np.ndarray  # (n, NL) layout.index_map
    state_weight: np.ndarray  # (m,) each state's pad multiplicity (the error norm)
    local: np.ndarray  # (NL + REDUCED,) a pad's local vector, then its reduced unknowns
    factored: np.ndarray  # (3,) FACTORED_*
    power: np.ndarray  # (3,) POWER_* at the latest RHS
    power_start: np.ndarray  # (3,) and at the step start
    contact_prev: np.ndarray  # (n,) bool: in contact at the step start
    contact_now: np.ndarray  # (n,) and at its end
    contact_tmp: np.ndarray  # (n,) scratch
    values_start: np.ndarray  # (VALUES, n) rows.row_values at the step start
    values_mid: np.ndarray  # at its midpoint
    values_end: np.ndarray  # at its end
    nodes: np.ndarray  # (3,) those three times
    guess_saved: np.ndarray  # (n, GUESS_COLUMNS) the EM warm start of the step end
    inductance: np.ndarray  # (n,) L_k at the step start
    inductance_end: np.ndarray  # (n,) and at its end
    heights_start: np.ndarray  # (n, k) contact points' heights at the step start
    heights_mid: np.ndarray
    heights_end: np.ndarray
    pattern_start: np.ndarray  # (n, k) bool: which points touch at the step start
    pattern_end: np.ndarray  # and at its end


@numba.njit(cache=True, error_model="numpy")
def segment(t, y, t_bound, h, energy, packed_model, atol, rtol, max_step, watch, gap_threshold,
            contact_ref, last_contact, next_output_t, output_interval, rows, thermal, peaks,
            stats, exact_rows):
    """Integrate from t towards t_bound; stop early at a watched event. Returns (status, t, h,
    next output time); y, energy, last_contact, rows, peaks (PEAK_*) and stats (ST_*) are
    updated in place. ``packed_model``: layout.packed.

    Allocates the work arrays (the one function with numba's reference counting) and runs
    :func:`advance` on them."""
    model = unpacked(packed_model)
    m = y.shape[0]
    n = contact_ref.shape[0]
    ws = workspace(n, model.contact_points.shape[1])
    f0, dfdt, fs, scratch = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    k1, k2, k3, y1, f1, ynew, f2 = (np.empty(m), np.empty(m), np.empty(m), np.empty(m),
                                    np.empty(m), np.empty(m), np.empty(m))
    yprobe = np.empty(m)
    jac = np.empty((n, NL, NL))
    coupling, lu, piv, z = np.empty(n), np.empty((n, NL, NL)), np.empty((n, NL), np.int64), \
        np.empty(m)
    index = index_map(n)
    # Identical pads grouped (see groups.PadGroups): entry k stands for multiplicity[k] pads,
    # and the error norm is the one of the full system (each state weighted by its pad's
    # count).
    multiplicity = model.multiplicity
    state_weight = np.empty(m)
    for k in range(n):
        for ls in range(NL):
            state_weight[index[k, ls]] = multiplicity[k]
    weight_total = 0.0
    for i in range(m):
        weight_total += state_weight[i]
    local = np.empty(NL + REDUCED)  # a pad's local vector, then its reduced unknowns
    factored = np.array([-1.0, -1.0, 0.0])
    power = np.empty(3)
    contact_prev, contact_now, contact_tmp = (np.empty(n, np.bool_), np.empty(n, np.bool_),
                                              np.empty(n, np.bool_))
    # The row_values columns at the step start, midpoint and end.
    values_start, values_mid, values_end = (np.empty((VALUES, n)), np.empty((VALUES, n)),
                                            np.empty((VALUES, n)))
    nodes = np.empty(3)
    guess_saved = np.empty((n, GUESS_COLUMNS))
    inductance, inductance_end = np.empty(n), np.empty(n)  # L_k at the step's start and end
    n_points = model.contact_points.shape[1]
    heights_start, heights_mid, heights_end = (np.empty((n, n_points)),
                                               np.empty((n, n_points)),
                                               np.empty((n, n_points)))
    pattern_start, pattern_end = np.empty((n, n_points), np.bool_), np.empty((n, n_points),
                                                                               np.bool_)
    arrays = SegmentArrays(f0, dfdt, fs, scratch, k1, k2, k3, y1, f1, ynew, f2, yprobe, jac,
                           coupling, lu, piv, z, index, state_weight, local, factored, power,
                           np.empty(3), contact_prev, contact_now, contact_tmp, values_start,
                           values_mid, values_end, nodes, guess_saved, inductance,
                           inductance_end, heights_start, heights_mid, heights_end,
                           pattern_start, pattern_end)
    return advance(t, y, t_bound, h, energy, model, atol, rtol, max_step, watch, gap_threshold,
                   contact_ref, last_contact, next_output_t, output_interval, rows, thermal,
                   peaks, stats, exact_rows, ws, arrays, weight_total)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def advance(t, y, t_bound, h, energy, model, atol, rtol, max_step, watch, gap_threshold,
            contact_ref, last_contact, next_output_t, output_interval, rows, thermal, peaks,
            stats, exact_rows, ws, arrays, weight_total):
    """segment's steps on its work arrays (SegmentArrays), compiled without reference
    counting: the loop passes the model, the workspace and many arrays to its helpers at
    every step, which numba's counting would pay for at each call."""
    (f0, dfdt, fs, scratch, k1, k2, k3, y1, f1, ynew, f2, yprobe, jac, coupling, lu, piv, z,
     index, state_weight, local, factored, power, power_start, contact_prev, contact_now,
     contact_tmp, values_start, values_mid, values_end, nodes, guess_saved, inductance,
     inductance_end, heights_start, heights_mid, heights_end, pattern_start,
     pattern_end) = arrays
    m = y.shape[0]
    n = contact_ref.shape[0]
    n_points = heights_start.shape[1]
    multiplicity = model.multiplicity
    row_count = 0
    rhs(t, y, np.nan, model, ws, f0, power)
    copy1(power_start, power)
    stats[ST_RHS] += 1
    in_contact(ws.normal, contact_prev)
    jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power, inductance,
             stats)
    row_values(ws, values_start)  # ws describes (t, y) after jacobian
    contact_heights(ws, heights_start)
    for p in range(n):
        for c in range(n_points):
            pattern_start[p, c] = ws.normal[p, c] > 0.0
    jac_age = 0
    jac_fresh = True
    if h <= 0.0:
        h = _FIRST_STEP_S
    status = REACHED
    # A step holds at most max_step / output_interval + 1 samples: keep room for them.
    room = int(max_step / output_interval) + 2
    for _ in range(_MAX_STEPS_PER_CALL):
        if t >= t_bound - 1e-12:
            status = REACHED
            break
        if row_count + room > rows.shape[0]:
            status = CONTINUE
            break
        h = min(h, max_step)
        last = False
        if t + h >= t_bound - 1e-12 or t + 1.05 * h >= t_bound:
            h = t_bound - t
            last = True
        step(t, y, h, f0, dfdt, jac, coupling, model, ws, lu, piv, index, z, local, k1, k2, k3,
             y1, f1, ynew, f2, power, stats, factored)
        err = 0.0
        for i in range(m):
            scale = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
            err += state_weight[i] * (k3[i] / scale) ** 2
        err = math.sqrt(err / weight_total)
        if not (err <= 1.0):  # also catches NaN
            stats[ST_REJECTED] += 1
            # A fresh Jacobian only if the current one has served a few steps: rejections at
            # kinks of the model (PCHIP tables, contact switches) are not cured by a new J.
            if not jac_fresh and jac_age >= _REJECTION_JACOBIAN_AGE:
                jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power,
                         inductance, stats)
                jac_fresh = True
                jac_age = 0
            elif math.isnan(err):
                h *= 0.2
            else:
                h *= max(0.2, 0.8 * err ** (-1.0 / 3.0))
            if h < _MIN_STEP_S:
                raise RuntimeError("step size underflow")
            continue
        # Accepted: a watched event inside the step? Locate it and redo the step up to it.
        event = watched(t + h, ynew, f2, ws, watch, gap_threshold, contact_ref, contact_tmp,
                        multiplicity)
        if event:
            h = locate_event(t, y, k1, k2, h, model, ws, fs, power, yprobe, watch,
                             gap_threshold, contact_ref, contact_tmp, stats) * h
            step(t, y, h, f0, dfdt, jac, coupling, model, ws, lu, piv, index, z, local, k1, k2,
                 k3, y1, f1, ynew, f2, power, stats, factored)
            stats[ST_EVENTS] += 1
        accumulate_energy(energy, power_start, power, h)
        kink = record_step_end(ws, contact_now, inductance_end, values_end, heights_end,
                               pattern_start, pattern_end)
        track_peaks(peaks, t, h, y, ynew, k1, k2, multiplicity, ws.actuator[0])
        jac_stale = locate_contact_losses(t, h, y, k1, k2, model, ws, contact_prev, contact_now,
                                          last_contact)
        row_count, next_output_t = write_rows(
            t, h, y, k1, k2, yprobe, model, ws, rows, row_count, next_output_t,
            output_interval, thermal, peaks, stats, exact_rows, kink, guess_saved, nodes,
            values_start, values_mid, values_end, heights_start, heights_mid, heights_end)
        t = t + h
        copy1(y, ynew)
        copy1(f0, f2)
        copy1(inductance, inductance_end)
        copy2(values_start, values_end)
        copy2(pattern_start, pattern_end)
        copy2(heights_start, heights_end)
        copy1(contact_prev, contact_now)
        stats[ST_STEPS] += 1
        jac_age += 1
        jac_fresh = False
        if event:
            status = EVENT
            break
        if last:
            status = REACHED
            break
        if jac_stale or jac_age >= _JACOBIAN_MAX_AGE:
            # ws must describe (t, y) for the coupling term: re-evaluate inside jacobian.
            jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power,
                     inductance, stats)
            jac_age = 0
            jac_fresh = True
        else:
            # The Jacobian may serve many steps, ∂f/∂t may not: the forcing (ramp, servo
            # reference, supply profile) moves with t, and a stale ∂f/∂t costs the W-method's
            # error estimate its accuracy.
            time_derivative(t, model, inductance, fs, dfdt)
        factor = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.8 * err ** (-1.0 / 3.0)))
        h *= factor
    else:
        status = CONTINUE
    stats[ST_ROWS] = row_count
    return status, t, h, next_output_t
