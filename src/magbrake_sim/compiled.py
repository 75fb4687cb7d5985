"""``method="compiled"``: the coupled rig (circuit, EM model, 6-DOF pads, actuator law)
integrated in numba, for EM models that provide a compiled kernel (magnetic_circuit, lumped,
table and the default configuration's flux_map).

Method: the Rosenbrock-W triple of Shampine and Reichelt (MATLAB's ode23s): L-stable,
second order for *any* Jacobian approximation W (so a Jacobian may be reused over many
steps), an embedded third-order error estimate, first-same-as-last (two right-hand sides per
step) and a C1-accurate dense output. ∂f/∂t, which unlike the Jacobian is renewed at every
step (the forcing moves with t, and a stale ∂f/∂t doubles the steps), is exact and costs no
right-hand side: only the supply set-point and the actuator law depend on t.
Per step it solves three linear systems with W = I − h d J, d = 1/(2 + √2). The Jacobian is
the per-pad block (14 × 14: current, temperature, 12 mechanical states) by finite
differences, every pad at once, plus the only
coupling between pads, the rank-1 common-resistance term −R_c/L_k of the parallel circuit,
handled exactly by Sherman–Morrison: the cost is linear in the number of distinct pads
(identical pads in parallel are integrated once with their multiplicity: _PadGroups).
The block's position rows are exactly ṙ = v, θ̇ = ω, so W is solved on an 8 × 8 system per
pad (positions eliminated, see _block_solve).

Why this and not a compiled copy of the fixed-step partitioned scheme with step doubling:
that scheme is first order (sequence transitions aside), so at the stiff integrator's
accuracy it needs ~10⁴ steps on the 0.35 s window, against a few hundred here (see
benchmarks/results_core.md).

Every physics formula comes from the shared kernels (EM models' packed kernels, circuit
``parallel_rates``, mechanics ``kinematics``/``applied_loads``/``contact_loads``); this module
holds the integrator, the event location and the output sampling. The sequence's state
machine stays in Python (:class:`magbrake_sim.sequence.TestSequence`): the compiled segment
stops at the first instant (bisection on the dense output, to ``EVENT_RESOLUTION_S``) at which
a watched observable could trigger a transition (force-mode pad gap above the detachment
gap, steady current in the contact phase, a contact change while lowering); the driver then
asks the sequence (``probe``/``update``) and restarts. Contact loss instants (the detachment
time) are located per pad inside the segment without stopping. Output rows of steps that
hold two or more take their loads from one midpoint evaluation per step (see _segment,
``EXACT_ROWS``).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .circuit import foldback, parallel_rates, profile_rate, profile_value
from .em.analytic import LumpedModel, TableModel, lumped_packed, table_packed
from .em.flux_map_kernel import flux_map_packed
from .em.magnetic_circuit import GUESS_COLUMNS, OUT_COLUMNS, MagneticCircuitModel, circuit_packed
from .errors import ModelError, SolverError
from .kernels import actuator_law, actuator_law_rate, applied_loads, contact_loads, kinematics
from .sequence import MODE_FORCE, Observation

__all__ = ["run_compiled", "compiled_em", "EVENT_RESOLUTION_S"]

EVENT_RESOLUTION_S = 1e-9  # transitions and contact losses are located to this
GROUP_TOLERANCE = 1e-6  # pads' states closer than this × the error scale are one group
# Output rows: False (default) interpolates the loads of steps holding two or more rows from
# one evaluation at the step midpoint (see _segment); True evaluates every row exactly on the
# dense output (the reference, for tests and benchmarks).
EXACT_ROWS = False
_NL = 14  # local states per pad: j, T, r (3), θ (3), v (3), ω (3)
_D = 1.0 / (2.0 + math.sqrt(2.0))
_E32 = 6.0 + math.sqrt(2.0)
_MAX_STEPS_PER_CALL = 200000
_REJECTION_JACOBIAN_AGE = 4  # accepted steps before a rejection refreshes the Jacobian
_CHAINED_TRANSITIONS = 8  # sequence transitions applied at one instant, at most
_JACOBIAN_MAX_AGE = 40  # accepted steps before a fresh Jacobian (it is a W-method: any J works)
_EM_CODES: dict[type, tuple[int, str]] = {
    MagneticCircuitModel: (0, "magnetic_circuit"), LumpedModel: (1, "lumped"),
    TableModel: (2, "table")}
_FLUX_MAP_CODE = 3  # FluxMapModel (its class lives in the FEM package, see compiled_em)
# Statuses of a compiled segment.
_REACHED, _EVENT, _CONTINUE = 0, 1, 2
# Indices of the integer statistics.
_ST_STEPS, _ST_REJECTED, _ST_RHS, _ST_JAC, _ST_EVENTS, _ST_ROWS, _ST_FACTOR = range(7)


def compiled_em(model) -> tuple[int, np.ndarray, np.ndarray]:
    """(kernel code, packed parameters, tables) of an EM model with a compiled kernel."""
    from .fem.models import FluxMapModel  # the FEM package, only once a compiled run starts
    codes = {**_EM_CODES, FluxMapModel: (_FLUX_MAP_CODE, "flux_map")}
    entry = codes.get(type(model))
    if entry is None:
        raise ModelError(f"method 'compiled' needs an EM model with a compiled kernel "
                         f"({', '.join(name for _, name in codes.values())}); "
                         f"'{model.name}' has none: use method 'stiff' or 'fixed'")
    params, tables = model.packed()
    return entry[0], np.ascontiguousarray(params, float), np.ascontiguousarray(tables, float)


# -- the right-hand side ---------------------------------------------------------------------
# Reference counting: numba increments and decrements the count of every array a function
# holds (its arguments, the members of the ``model`` and ``ws`` tuples, every view), with an
# atomic operation each, unless its pruning pass can pair them up. Measured: 129 pairs per
# 1-pad RHS, a third of a window run's time. So the functions called per step or per RHS
# allocate nothing and are compiled without the runtime (_nrt=False: no counting at all; an
# allocation in them fails to compile); only _segment, which allocates the work arrays once,
# keeps it. The arrays are owned by _segment's caller for the whole call. error_model="numpy":
# a division by zero gives inf/NaN, which the error norm rejects (a NaN step ends in a
# SolverError), instead of raising (the raise paths also defeat the pruning).
@numba.njit(cache=True, inline="always", error_model="numpy")
def _em(code, current, pose, params, tables, guess, out):
    if code == 0:
        circuit_packed(current, pose, params, tables, guess, out)
    elif code == 1:
        lumped_packed(current, pose, params, tables, guess, out)
    elif code == 2:
        table_packed(current, pose, params, tables, guess, out)
    else:
        flux_map_packed(current, pose, params, tables, guess, out)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _g(n, k, ls):
    """Global index of pad k's local state ls in Rig's packed layout (parallel: m = n)."""
    if ls < 2:
        return ls * n + k
    return 2 * n + 3 * n * ((ls - 2) // 3) + 3 * k + (ls - 2) % 3


@numba.njit(cache=True, inline="always", error_model="numpy")
def _actuator(t, gap, gap_rate, seq, sc, out):
    """The sequence's actuator law for the segment's modes (the one kernel both use)."""
    actuator_law(t, gap, gap_rate, seq, sc[5], sc[6], sc[7], out)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _geometry(y, model, ws):
    """State -> pose, rate and contact loads in ``ws`` (no EM); returns Σ j."""
    com, points, sc, fric_s, fric_c = model[3], model[4], model[10], model[11], model[12]
    (r2, th2, v2, w2, pose, rate, arms, pvel, emout, guess, act, load, cforce, cmom, normal,
     current) = ws[:16]
    n = pose.shape[0]
    multiplicity = model[16]
    supply = 0.0
    for k in range(n):
        current[k] = y[k]
        supply += multiplicity[k] * y[k]
        for a in range(3):
            r2[k, a] = y[2 * n + 3 * k + a]
            th2[k, a] = y[5 * n + 3 * k + a]
            v2[k, a] = y[8 * n + 3 * k + a]
            w2[k, a] = y[11 * n + 3 * k + a]
    kinematics(r2, th2, v2, w2, com, points, pose, rate, arms, pvel, ws[21])
    contact_loads(r2, arms, pvel, sc[3], sc[4], fric_s, fric_c, cforce, cmom, normal)
    return supply


@numba.njit(cache=True, inline="always", error_model="numpy")
def _loads(t, y, model, ws):
    """Pose, rate, contact loads, EM output and actuator force at (t, y) in ``ws``."""
    supply = _geometry(y, model, ws)
    pose, rate, emout, guess, act, current = ws[4], ws[5], ws[8], ws[9], ws[10], ws[15]
    _em(model[0], current, pose, model[1], model[2], guess, emout)  # updates the warm start
    _actuator(t, pose[:, 1], rate[:, 1], model[9], model[10], act)
    return supply


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _rhs(t, y, frozen_supply, model, ws, dy, power):
    """dy/dt (ODE part) and (supply power, loss, field's mechanical power) at (t, y). With a
    finite ``frozen_supply`` the common-resistance drop uses it instead of Σ j (block
    Jacobian). Leaves pose, rate, EM output, actuator and contact loads in ``ws``."""
    mass, gravity, gen_mass, circ, sc, prof_t, prof_v, thermal, multiplicity = (
        model[5], model[6], model[7], model[8], model[10], model[13], model[14], model[15],
        model[16])
    (r2, th2, v2, w2, pose, rate, arms, pvel, emout, guess, act, load, cforce, cmom, normal,
     current, emf, dj, dtemp, fy, mom, rot) = ws
    n = pose.shape[0]
    supply = _loads(t, y, model, ws)
    if not math.isnan(frozen_supply):
        supply = frozen_supply
    mech_power = 0.0
    for k in range(n):
        e = 0.0
        for q in range(6):
            e += emout[k, 2 + q] * rate[k, q]
            mech_power += multiplicity[k] * emout[k, 8 + q] * rate[k, q]
        emf[k] = e
        for a in range(3):
            fy[k, a] = emout[k, 8 + a]
            mom[k, a] = emout[k, 11 + a]
    set_v = profile_value(int(sc[8]), prof_t, prof_v, t)
    supply_power, loss = parallel_rates(
        set_v, supply, sc[0], sc[1], current, y[n:2 * n], emout[:, 1], emf, circ[:, 0],
        circ[:, 1], thermal, circ[:, 3], circ[:, 4], circ[:, 5], multiplicity, dj, dtemp)
    applied_loads(rot, model[3], mass, gravity, fy, mom, act, load)
    for k in range(n):
        dy[k] = dj[k]
        dy[n + k] = dtemp[k]
        for a in range(3):
            dy[2 * n + 3 * k + a] = v2[k, a]
            dy[5 * n + 3 * k + a] = w2[k, a]
            dy[8 * n + 3 * k + a] = (load[k, a] + cforce[k, a]) / gen_mass[k, a]
            dy[11 * n + 3 * k + a] = (load[k, 3 + a] + cmom[k, a]) / gen_mass[k, 3 + a]
    power[0] = supply_power
    power[1] = loss
    power[2] = mech_power


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def _copy1(dst, src):
    """dst[:] = src for 1-D arrays (a slice assignment may copy the source to a temporary:
    an allocation per call)."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def _copy2(dst, src):
    """dst[:] = src for 2-D arrays (see _copy1)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


# -- linear algebra: per-pad LU plus the rank-1 circuit coupling ----------------------------
@numba.njit(cache=True, error_model="numpy")
def _index_map(n):
    """Global index of every pad's local states (see _g), looked up in the solves."""
    index = np.empty((n, _NL), np.int64)
    for k in range(n):
        for ls in range(_NL):
            index[k, ls] = _g(n, k, ls)
    return index


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _lu_factor(lu, piv, k):
    """In-place LU with partial pivoting of pad k's reduced 8 × 8 system lu[k, :8, :8]
    (indexed through k rather than on a view: measurably cheaper at this size)."""
    for c in range(8):
        p = c
        big = abs(lu[k, c, c])
        for r in range(c + 1, 8):
            if abs(lu[k, r, c]) > big:
                big = abs(lu[k, r, c])
                p = r
        piv[k, c] = p
        if p != c:
            for q in range(8):
                lu[k, c, q], lu[k, p, q] = lu[k, p, q], lu[k, c, q]
        inv = 1.0 / lu[k, c, c]
        for r in range(c + 1, 8):
            lu[k, r, c] *= inv
            f = lu[k, r, c]
            if f != 0.0:
                for q in range(c + 1, 8):
                    lu[k, r, q] -= f * lu[k, c, q]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _lu_solve(lu, piv, k, x):
    for c in range(8):
        p = piv[k, c]
        if p != c:
            x[c], x[p] = x[p], x[c]
    for r in range(1, 8):
        s = x[r]
        for q in range(r):
            s -= lu[k, r, q] * x[q]
        x[r] = s
    for r in range(7, -1, -1):
        s = x[r]
        for q in range(r + 1, 8):
            s -= lu[k, r, q] * x[q]
        x[r] = s / lu[k, r, r]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _reduced(a):
    """Local index of the reduced system's unknown a: j, T, then v (3), ω (3)."""
    return a if a < 2 else a + 6


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _block_solve(lu, piv, index, b, local):
    """b <- D⁻¹ b for the block-diagonal W = I − h d J. The position rows of J are exactly
    ṙ = v, θ̇ = ω, so each pad's positions are eliminated: x_p = b_p + h d x_v(p), and an 8 × 8
    system remains for (j, T, v, ω), factored in lu[k, :8, :8]; lu[k, :8, 8:] holds
    h d ∂f/∂(r, θ) of those rows and lu[k, 8, 0] h d (see _factor). ``index`` is _index_map."""
    n = lu.shape[0]
    x = local[_NL:]
    for k in range(n):
        for ls in range(_NL):
            local[ls] = b[index[k, ls]]
        for a in range(8):
            v = local[_reduced(a)]
            for q in range(6):
                v += lu[k, a, 8 + q] * local[2 + q]
            x[a] = v
        _lu_solve(lu, piv, k, x)
        hd = lu[k, 8, 0]
        for q in range(6):
            b[index[k, 2 + q]] = local[2 + q] + hd * x[2 + q]
        for a in range(8):
            b[index[k, _reduced(a)]] = x[a]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _factor(jac, coupling, h, lu, piv, index, z, local, multiplicity):
    """LU of each pad's I − h d J_k, and z = D⁻¹u for the rank-1 term u wᵀ (u_k = h d R/L_k
    in pad k's current row; w = ``multiplicity``, since I_s = Σ w_k j_k). Returns 1 + wᵀz
    (Sherman–Morrison denominator)."""
    n = jac.shape[0]
    hd = h * _D
    for k in range(n):
        for a in range(8):
            ra = _reduced(a)
            for b in range(8):
                w = -hd * jac[k, ra, _reduced(b)]
                if b >= 2:  # the position paired with velocity b, eliminated
                    w -= hd * hd * jac[k, ra, b]
                lu[k, a, b] = w
            lu[k, a, a] += 1.0
            for q in range(6):
                lu[k, a, 8 + q] = hd * jac[k, ra, 2 + q]
        lu[k, 8, 0] = hd
        _lu_factor(lu, piv, k)
    z[:] = 0.0
    for k in range(n):
        z[k] = hd * coupling[k]
    _block_solve(lu, piv, index, z, local)
    total = 1.0
    for k in range(n):
        total += multiplicity[k] * z[k]
    return total


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _solve(lu, piv, index, z, denominator, b, local, multiplicity):
    """b <- W⁻¹ b (Sherman–Morrison on the block-diagonal LU)."""
    n = lu.shape[0]
    _block_solve(lu, piv, index, b, local)
    s = 0.0
    for k in range(n):
        s += multiplicity[k] * b[k]
    f = s / denominator
    for i in range(b.shape[0]):
        b[i] -= f * z[i]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _time_derivative(t, model, inductance, rate, dfdt):
    """dfdt = ∂f/∂t at (t, y), exactly: only the supply set-point and the actuator law depend
    on t explicitly, so ∂(dj_k/dt)/∂t = (dV/dt) / L_k (the fold-back droop has ∂V/∂V_set = 1)
    and ∂(dv_y,k/dt)/∂t = (∂F_act,k/∂t) / m_k, nothing else. ``inductance`` (n,): L_k at
    (t, y); ``rate`` (n,): scratch for the actuator's rate. (It was a forward difference, one
    RHS per step: ~12-15 % of a window run's evaluations.)"""
    sc, gen_mass = model[10], model[7]
    n = inductance.shape[0]
    dfdt[:] = 0.0
    voltage_rate = profile_rate(int(sc[8]), model[13], model[14], t)
    actuator_law_rate(t, model[9], sc[5], sc[6], sc[7], rate)
    for k in range(n):
        dfdt[k] = voltage_rate / inductance[k]
        dfdt[8 * n + 3 * k + 1] = rate[k] / gen_mass[k, 1]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power, inductance,
              stats):
    """Per-pad block Jacobian by forward differences (each local column perturbed on every
    pad at once: pads are coupled only through Σ j, held fixed here and restored exactly as
    the rank-1 ``coupling`` −∂ḋj_k/∂I_s·… = (R_c + fold-back slope)/L_k), and ∂f/∂t;
    ``inductance`` gets L_k at (t, y)."""
    n = jac.shape[0]
    sc, multiplicity = model[10], model[16]
    supply = 0.0
    for k in range(n):
        supply += multiplicity[k] * y[k]
    eps = math.sqrt(np.finfo(np.float64).eps)
    thermal = False
    for k in range(n):
        thermal = thermal or model[15][k]
    for ls in range(_NL):
        if ls == 1 and not thermal:
            # No pad heats: the temperatures are constants (their rows of J and of every
            # right-hand side of W's solves are zero), so their column never acts.
            for k in range(n):
                for r in range(_NL):
                    jac[k, r, 1] = 0.0
            continue
        _copy1(scratch, y)
        for k in range(n):
            i = _g(n, k, ls)
            step = eps * max(abs(y[i]), atol[i] * 1e3)
            scratch[i] = y[i] + step
        _rhs(t, scratch, supply, model, ws, fs, power)
        stats[_ST_RHS] += 1
        for k in range(n):
            i = _g(n, k, ls)
            step = scratch[i] - y[i]  # the representable step
            for r in range(_NL):
                jac[k, r, ls] = (fs[_g(n, k, r)] - f0[_g(n, k, r)]) / step
    slope = sc[0] + foldback(0.0, supply, sc[1])[1]
    # Base evaluation again: leaves ws (inductance, warm start) at (t, y).
    _rhs(t, y, np.nan, model, ws, f0, power)
    stats[_ST_RHS] += 1
    emout = ws[8]
    for k in range(n):
        coupling[k] = slope / emout[k, 1]
        inductance[k] = emout[k, 1]
    _time_derivative(t, model, inductance, fs, dfdt)
    stats[_ST_JAC] += 1


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _interpolate(y0, k1, k2, h, s, out):
    """ode23s dense output at t0 + s h."""
    a = s * (1.0 - s) / (1.0 - 2.0 * _D)
    b = s * (s - 2.0 * _D) / (1.0 - 2.0 * _D)
    for i in range(y0.shape[0]):
        out[i] = y0[i] + h * (a * k1[i] + b * k2[i])


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _pad_in_contact_at(y0, k1, k2, h, s, model, ws, p):
    """Whether pad p is in contact at t0 + s h on the step's dense output, evaluating pad p
    only (a contact-loss search per pad then costs O(1), not O(n))."""
    r2, th2, v2, w2, pose, rate, arms, pvel = ws[:8]
    cforce, cmom, normal = ws[12], ws[13], ws[14]
    com, points, sc = model[3], model[4], model[10]
    n = pose.shape[0]
    a = s * (1.0 - s) / (1.0 - 2.0 * _D)
    b = s * (s - 2.0 * _D) / (1.0 - 2.0 * _D)
    for c in range(3):
        i = 2 * n + 3 * p + c
        r2[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
        i += 3 * n
        th2[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
        i += 3 * n
        v2[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
        i += 3 * n
        w2[p, c] = y0[i] + h * (a * k1[i] + b * k2[i])
    q = slice(p, p + 1)
    kinematics(r2[q], th2[q], v2[q], w2[q], com[q], points[q], pose[q], rate[q], arms[q], pvel[q],
               ws[21][q])
    contact_loads(r2[q], arms[q], pvel[q], sc[3], sc[4], model[11], model[12], cforce[q], cmom[q],
                  normal[q])
    for c in range(normal.shape[1]):
        if normal[p, c] > 0.0:
            return True
    return False


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _in_contact(normal, out):
    for k in range(normal.shape[0]):
        c = False
        for p in range(normal.shape[1]):
            if normal[k, p] > 0.0:
                c = True
        out[k] = c


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _watched(t, y, dy, ws, watch, gap_threshold, contact_ref, contact_now, multiplicity):
    """Whether a watched observable is set at a state whose RHS has just been evaluated:
    watch = (steady-current flag, its earliest time, its tolerance, contact flag)."""
    pose, normal = ws[4], ws[14]
    n = pose.shape[0]
    for k in range(n):
        if pose[k, 1] > gap_threshold[k]:
            return True
    if watch[3] > 0.5:
        _in_contact(normal, contact_now)
        for k in range(n):
            if contact_now[k] != contact_ref[k]:
                return True
    if watch[0] > 0.5 and t >= watch[1] - 1e-12:
        supply = 0.0
        rate = 0.0
        for k in range(n):
            supply += multiplicity[k] * y[k]
            rate += multiplicity[k] * dy[k]
        if abs(rate) <= watch[2] * max(abs(supply), 1e-9):
            return True
    return False


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _sample(t, y, model, ws, row, thermal):
    """One output row (the columns of simulate's _Recorder) at (t, y)."""
    supply = _loads(t, y, model, ws)
    pose, emout, act, cforce = ws[4], ws[8], ws[10], ws[12]
    sc, prof_t, prof_v = model[10], model[13], model[14]
    n = pose.shape[0]
    row[0] = t
    row[1] = foldback(profile_value(int(sc[8]), prof_t, prof_v, t), supply, sc[1])[0]
    row[2] = supply
    row[3] = act[0]
    row[4] = pose[0, 1]
    for k in range(n):
        row[5 + 5 * k] = y[k]
        row[6 + 5 * k] = pose[k, 1]
        row[7 + 5 * k] = emout[k, 9]
        row[8 + 5 * k] = cforce[k, 1]
        row[9 + 5 * k] = act[k]
        if thermal:
            row[5 + 5 * n + k] = y[n + k]
    return supply, act[0]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _row_values(ws, out):
    """The non-state per-pad row columns at the state ws describes: out = (gap, EM force y,
    contact force y, actuator force) × pads."""
    pose, emout, act, cforce = ws[4], ws[8], ws[10], ws[12]
    for k in range(pose.shape[0]):
        out[0, k] = pose[k, 1]
        out[1, k] = emout[k, 9]
        out[2, k] = cforce[k, 1]
        out[3, k] = act[k]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _contact_heights(ws, out):
    """Height of every contact point above the rail (negative: penetration), from ws."""
    r2, arms = ws[0], ws[6]
    for k in range(out.shape[0]):
        for c in range(out.shape[1]):
            out[k, c] = r2[k, 1] + arms[k, c, 1]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _no_contact_switch(h0, hm, h1, normal_mid):
    """Whether no contact point can touch or lift inside the step, given its heights at the
    step start, the dense output's midpoint and the end (the dense output is quadratic in
    time, so the heights are too, to the rotation's curvature) and the midpoint's normal
    forces: a point in contact at the midpoint must be penetrating throughout, one out of
    contact above the rail throughout (the caller checks the ends' contact flags)."""
    for k in range(h0.shape[0]):
        for c in range(h0.shape[1]):
            a, b, e = h0[k, c], hm[k, c], h1[k, c]
            lin = -3.0 * a + 4.0 * b - e
            quad = 2.0 * a - 4.0 * b + 2.0 * e
            extreme = b
            if quad != 0.0:
                s = -lin / (2.0 * quad)
                if 0.0 < s < 1.0:
                    extreme = a + s * (lin + s * quad)
            if normal_mid[k, c] > 0.0:
                if max(a, b, e, extreme) >= 0.0:
                    return False
            elif min(a, b, e, extreme) <= 0.0:
                return False
    return True


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _sample_interpolated(t, s, y0, k1, k2, h, nodes, va, vb, vc, model, row, thermal):
    """One output row at t = t0 + s h without an EM or contact evaluation: currents and
    temperatures from the step's dense output (as _sample), the per-pad gap, EM force,
    contact force and actuator force by the quadratic through their exact values va, vb, vc
    at the times ``nodes`` (see _segment)."""
    sc, prof_t, prof_v = model[10], model[13], model[14]
    n = va.shape[1]
    a = s * (1.0 - s) / (1.0 - 2.0 * _D)
    b = s * (s - 2.0 * _D) / (1.0 - 2.0 * _D)
    ta, tb, tc = nodes[0], nodes[1], nodes[2]
    la = (t - tb) * (t - tc) / ((ta - tb) * (ta - tc))
    lb = (t - ta) * (t - tc) / ((tb - ta) * (tb - tc))
    lc = (t - ta) * (t - tb) / ((tc - ta) * (tc - tb))
    multiplicity = model[16]
    supply = 0.0
    for k in range(n):
        j = y0[k] + h * (a * k1[k] + b * k2[k])
        supply += multiplicity[k] * j
        row[5 + 5 * k] = j
        for c in range(4):
            row[6 + 5 * k + c] = la * va[c, k] + lb * vb[c, k] + lc * vc[c, k]
        if thermal:
            i = n + k
            row[5 + 5 * n + k] = y0[i] + h * (a * k1[i] + b * k2[i])
    row[0] = t
    row[1] = foldback(profile_value(int(sc[8]), prof_t, prof_v, t), supply, sc[1])[0]
    row[2] = supply
    row[3] = row[9]
    row[4] = row[6]
    return supply, row[3]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _step(t, y, h, f0, dfdt, jac, coupling, model, ws, lu, piv, index, z, local, k1, k2, k3, y1,
          f1, ynew, f2, power, stats, factored):
    """One Rosenbrock-W step: ynew, f2 = f(t + h, ynew), the error estimate in k3 and the
    power at ynew in ``power``."""
    # W is refactored only for a new step size or Jacobian: factored = (h, Jacobian count,
    # Sherman–Morrison denominator) of the LU in lu/piv/z. (Keeping the LU of a nearby step
    # size, W = I − h d (h_f / h) J, which a W-method allows, saved 5-7 % but moved the
    # steady-current instant beyond test_compiled's bound: results_core.md, session 3.)
    if factored[0] != h or factored[1] != stats[_ST_JAC]:
        factored[2] = _factor(jac, coupling, h, lu, piv, index, z, local, model[16])
        stats[_ST_FACTOR] += 1
        factored[0] = h
        factored[1] = stats[_ST_JAC]
    denominator = factored[2]
    m = y.shape[0]
    hd = h * _D
    for i in range(m):
        k1[i] = f0[i] + hd * dfdt[i]
    _solve(lu, piv, index, z, denominator, k1, local, model[16])
    for i in range(m):
        y1[i] = y[i] + 0.5 * h * k1[i]
    _rhs(t + 0.5 * h, y1, np.nan, model, ws, f1, power)
    for i in range(m):
        k2[i] = f1[i] - k1[i]
    _solve(lu, piv, index, z, denominator, k2, local, model[16])
    for i in range(m):
        k2[i] += k1[i]
        ynew[i] = y[i] + h * k2[i]
    _rhs(t + h, ynew, np.nan, model, ws, f2, power)
    for i in range(m):
        k3[i] = f2[i] - _E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) + hd * dfdt[i]
    _solve(lu, piv, index, z, denominator, k3, local, model[16])
    for i in range(m):
        k3[i] = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i])
    stats[_ST_RHS] += 2


@numba.njit(cache=True, error_model="numpy")
def _workspace(n, k):
    """Buffers of the RHS for n pads with k contact points each (see _rhs for the order)."""
    return (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
            np.empty((n, 6)), np.empty((n, 6)), np.empty((n, k, 3)), np.empty((n, k, 3)),
            np.zeros((n, OUT_COLUMNS)), np.zeros((n, GUESS_COLUMNS)), np.empty(n),
            np.empty((n, 6)),
            np.empty((n, 3)), np.empty((n, 3)), np.empty((n, k)), np.empty(n), np.empty(n),
            np.empty(n), np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3)))


@numba.njit(cache=True, error_model="numpy")
def _segment(t, y, t_bound, h, energy, model, atol, rtol, max_step, watch, gap_threshold,
             contact_ref, last_contact, next_output_t, output_interval, rows, thermal, peaks,
             stats, exact_rows):
    """Integrate from t towards t_bound; stop early at a watched event. Returns (status, t, h,
    next output time); y, energy, last_contact, rows, peaks and stats are updated in place.
    peaks = (peak supply current, its time, peak pad-1 actuator force, its time)."""
    m = y.shape[0]
    n = contact_ref.shape[0]
    ws = _workspace(n, model[4].shape[1])
    f0, dfdt, fs, scratch = np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    k1, k2, k3, y1, f1, ynew, f2 = (np.empty(m), np.empty(m), np.empty(m), np.empty(m),
                                    np.empty(m), np.empty(m), np.empty(m))
    yprobe = np.empty(m)
    jac = np.empty((n, _NL, _NL))
    coupling, lu, piv, z = np.empty(n), np.empty((n, _NL, _NL)), np.empty((n, _NL), np.int64), \
        np.empty(m)
    index = _index_map(n)
    # Identical pads grouped (see _PadGroups): entry k stands for multiplicity[k] pads, and
    # the error norm is the one of the full system (each state weighted by its pad's count).
    multiplicity = model[16]
    state_weight = np.empty(m)
    for k in range(n):
        for ls in range(_NL):
            state_weight[index[k, ls]] = multiplicity[k]
    weight_total = 0.0
    for i in range(m):
        weight_total += state_weight[i]
    local = np.empty(_NL + 8)  # a pad's local vector, then its reduced unknowns
    factored = np.array([-1.0, -1.0, 0.0])
    power = np.empty(3)
    contact_prev, contact_now, contact_tmp = (np.empty(n, np.bool_), np.empty(n, np.bool_),
                                              np.empty(n, np.bool_))
    # Non-state row columns (see _row_values) at the step start, midpoint and end.
    at_start, at_mid, at_end = np.empty((4, n)), np.empty((4, n)), np.empty((4, n))
    nodes = np.empty(3)
    guess_saved = np.empty((n, GUESS_COLUMNS))
    inductance, inductance_end = np.empty(n), np.empty(n)  # L_k at the step's start and end
    n_points = model[4].shape[1]
    heights_start, heights_mid, heights_end = (np.empty((n, n_points)),
                                               np.empty((n, n_points)),
                                               np.empty((n, n_points)))
    pattern_start, pattern_end = np.empty((n, n_points), np.bool_), np.empty((n, n_points),
                                                                               np.bool_)
    row_count = 0
    _rhs(t, y, np.nan, model, ws, f0, power)
    power_start = power.copy()
    stats[_ST_RHS] += 1
    _in_contact(ws[14], contact_prev)
    _jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power,
              inductance, stats)
    _row_values(ws, at_start)  # ws describes (t, y) after _jacobian
    _contact_heights(ws, heights_start)
    for p in range(n):
        for c in range(n_points):
            pattern_start[p, c] = ws[14][p, c] > 0.0
    jac_age = 0
    jac_fresh = True
    if h <= 0.0:
        h = 1e-5
    status = _REACHED
    # A step holds at most max_step / output_interval + 1 samples: keep room for them.
    room = int(max_step / output_interval) + 2
    for _ in range(_MAX_STEPS_PER_CALL):
        if t >= t_bound - 1e-12:
            status = _REACHED
            break
        if row_count + room > rows.shape[0]:
            status = _CONTINUE
            break
        h = min(h, max_step)
        last = False
        if t + h >= t_bound - 1e-12 or t + 1.05 * h >= t_bound:
            h = t_bound - t
            last = True
        _step(t, y, h, f0, dfdt, jac, coupling, model, ws, lu, piv, index, z, local, k1, k2, k3,
              y1, f1, ynew, f2, power, stats, factored)
        err = 0.0
        for i in range(m):
            scale = atol[i] + rtol * max(abs(y[i]), abs(ynew[i]))
            err += state_weight[i] * (k3[i] / scale) ** 2
        err = math.sqrt(err / weight_total)
        if not (err <= 1.0):  # also catches NaN
            stats[_ST_REJECTED] += 1
            # A fresh Jacobian only if the current one has served a few steps: rejections at
            # kinks of the model (PCHIP tables, contact switches) are not cured by a new J.
            if not jac_fresh and jac_age >= _REJECTION_JACOBIAN_AGE:
                _jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power,
                          inductance, stats)
                jac_fresh = True
                jac_age = 0
            elif math.isnan(err):
                h *= 0.2
            else:
                h *= max(0.2, 0.8 * err ** (-1.0 / 3.0))
            if h < 1e-14:
                raise RuntimeError("step size underflow")
            continue
        # Accepted: a watched event inside the step? Locate it and redo the step up to it.
        event = _watched(t + h, ynew, f2, ws, watch, gap_threshold, contact_ref, contact_tmp,
                         multiplicity)
        if event:
            lo, hi = 0.0, 1.0
            while (hi - lo) * h > EVENT_RESOLUTION_S:
                mid = 0.5 * (lo + hi)
                _interpolate(y, k1, k2, h, mid, yprobe)
                _rhs(t + mid * h, yprobe, np.nan, model, ws, fs, power)
                stats[_ST_RHS] += 1
                if _watched(t + mid * h, yprobe, fs, ws, watch, gap_threshold, contact_ref,
                            contact_tmp, multiplicity):
                    hi = mid
                else:
                    lo = mid
            h = hi * h
            _step(t, y, h, f0, dfdt, jac, coupling, model, ws, lu, piv, index, z, local, k1, k2,
                  k3, y1, f1, ynew, f2, power, stats, factored)
            stats[_ST_EVENTS] += 1
        t_new = t + h
        # Energies: trapezoidal rule on the accepted states (both powers are by-products).
        for q in range(3):
            energy[q] += 0.5 * h * (power_start[q] + power[q])
            power_start[q] = power[q]
        # Peaks at the step end (as the stiff driver's tracker), from the f2 evaluation.
        _in_contact(ws[14], contact_now)
        for p in range(n):
            inductance_end[p] = ws[8][p, 1]  # for ∂f/∂t at the next step's start
        _row_values(ws, at_end)
        _contact_heights(ws, heights_end)
        kink = False  # a contact point touched or lifted: the loads have a kink in the step
        for p in range(n):
            for c in range(n_points):
                pattern_end[p, c] = ws[14][p, c] > 0.0
                if pattern_end[p, c] != pattern_start[p, c]:
                    kink = True
        supply = 0.0
        for p in range(n):
            supply += multiplicity[p] * ynew[p]
        if supply > peaks[0]:
            peaks[0], peaks[1] = supply, t_new
        # A maximum inside the step: the dense output is quadratic in s, so it is explicit.
        c1, c2, supply0 = 0.0, 0.0, 0.0
        for p in range(n):
            c1 += multiplicity[p] * k1[p]
            c2 += multiplicity[p] * k2[p]
            supply0 += multiplicity[p] * y[p]
        if c1 != c2:
            s_max = (c1 - 2.0 * _D * c2) / (2.0 * (c1 - c2))
            if 0.0 < s_max < 1.0:
                inside = (supply0
                          + h * ((s_max - s_max * s_max) * c1
                                 + (s_max * s_max - 2.0 * _D * s_max) * c2) / (1.0 - 2.0 * _D))
                if inside > peaks[0]:
                    peaks[0], peaks[1] = inside, t + s_max * h
        if ws[10][0] > peaks[2]:
            peaks[2], peaks[3] = ws[10][0], t_new
        # Contact losses inside the step, per pad, on the dense output (the detachment time).
        jac_stale = False
        for p in range(n):
            if contact_now[p] != contact_prev[p]:
                jac_stale = True  # the contact law switched: refresh the Jacobian
            if contact_now[p]:
                last_contact[p] = t_new
            elif contact_prev[p]:
                lo, hi = 0.0, 1.0
                while (hi - lo) * h > EVENT_RESOLUTION_S:
                    mid = 0.5 * (lo + hi)
                    if _pad_in_contact_at(y, k1, k2, h, mid, model, ws, p):
                        lo = mid
                    else:
                        hi = mid
                last_contact[p] = t + lo * h
        # Output rows. In a step holding two rows or more, with no contact point touching or
        # lifting in it, the rows' non-state columns (gap, EM, contact and actuator forces)
        # come from the quadratic through their exact values at the step start, one
        # evaluation at the dense output's midpoint and the step end; currents and
        # temperatures from the dense output as before. Otherwise, for the table model (its
        # C1 PCHIP L(y) puts kinks in the force: measured 2.8e-4 of the peak force), and with
        # EXACT_ROWS, every row is an exact evaluation on the dense output. Interpolated vs
        # exact rows are bounded in test_compiled.py.
        due = 0
        if next_output_t <= t_new + 1e-12:
            due = int((t_new + 1e-12 - next_output_t) / output_interval) + 1
        # The rows must not steer the integration: keep the EM warm start of the step end
        # (else the two row modes' trajectories drift apart by the EM solver's tolerance).
        _copy2(guess_saved, ws[9])
        quadratic = False
        if due >= 2 and not exact_rows and not kink and model[0] != 2:
            _interpolate(y, k1, k2, h, 0.5, yprobe)
            _loads(t + 0.5 * h, yprobe, model, ws)
            _row_values(ws, at_mid)
            _contact_heights(ws, heights_mid)
            stats[_ST_RHS] += 1
            nodes[0], nodes[1], nodes[2] = t, t + 0.5 * h, t_new
            quadratic = _no_contact_switch(heights_start, heights_mid, heights_end, ws[14])
        while next_output_t <= t_new + 1e-12:
            if quadratic:
                supply, load = _sample_interpolated(
                    next_output_t, (next_output_t - t) / h, y, k1, k2, h, nodes, at_start,
                    at_mid, at_end, model, rows[row_count], thermal)
            else:
                _interpolate(y, k1, k2, h, (next_output_t - t) / h, yprobe)
                supply, load = _sample(next_output_t, yprobe, model, ws, rows[row_count],
                                       thermal)
                stats[_ST_RHS] += 1
            if supply > peaks[0]:
                peaks[0], peaks[1] = supply, next_output_t
            if load > peaks[2]:
                peaks[2], peaks[3] = load, next_output_t
            row_count += 1
            next_output_t += output_interval
        t = t_new
        _copy1(y, ynew)
        _copy1(f0, f2)
        _copy1(inductance, inductance_end)
        _copy2(ws[9], guess_saved)
        _copy2(at_start, at_end)
        _copy2(pattern_start, pattern_end)
        _copy2(heights_start, heights_end)
        _copy1(contact_prev, contact_now)
        stats[_ST_STEPS] += 1
        jac_age += 1
        jac_fresh = False
        if event:
            status = _EVENT
            break
        if last:
            status = _REACHED
            break
        if jac_stale or jac_age >= _JACOBIAN_MAX_AGE:
            # ws must describe (t, y) for the coupling term: re-evaluate inside _jacobian.
            _jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power,
                      inductance, stats)
            jac_age = 0
            jac_fresh = True
        else:
            # The Jacobian may serve many steps, ∂f/∂t may not: the forcing (ramp, servo
            # reference, supply profile) moves with t, and a stale ∂f/∂t costs the W-method's
            # error estimate its accuracy (lumped: 268 steps with it, 125 with a fresh one).
            _time_derivative(t, model, inductance, fs, dfdt)
        factor = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.8 * err ** (-1.0 / 3.0)))
        h *= factor
    else:
        status = _CONTINUE
    stats[_ST_ROWS] = row_count
    return status, t, h, next_output_t


# -- the Python driver ---------------------------------------------------------------------
def _check_supported(rig, voltage, external) -> None:
    circuit = rig.circuit
    if external is not None or voltage is not circuit.profile:
        raise SolverError("method 'compiled' runs the configured supply profile and test "
                          "sequence only; for external commands use method 'stiff' or 'fixed'")
    if not circuit.diagonal:
        raise SolverError("method 'compiled' supports pads in parallel without mutual "
                          "inductance; for series or coupled pads use method 'stiff'")
    if circuit.profile.table is None:
        raise SolverError("method 'compiled' needs a tabulated supply profile")


def _model_tuple(rig, em: tuple[int, np.ndarray, np.ndarray]):
    """Everything the compiled RHS reads, as one typed tuple; the sequence columns are
    refreshed per segment (see TestSequence.actuator_columns)."""
    mech, circuit, seq = rig.mechanics, rig.circuit, rig.sequence
    p = circuit.params
    circ = np.ascontiguousarray(np.column_stack([
        p.resistance_20C_ohm, p.alpha_per_K, p.thermal_enabled.astype(float),
        p.heat_capacity_J_per_K, p.thermal_resistance_K_per_W, p.ambient_C]))
    kind, times, values = circuit.profile.table
    s = seq.s
    sc = np.array([p.common_resistance_ohm, circuit.limit_A, 0.0, mech.stiffness, mech.damping,
                   s.servo_bandwidth_rad_s, s.lift_stiffness_N_per_m, s.lift_damping_N_s_per_m,
                   float(kind)])
    code, params, tables = em
    # Indices: 0 code, 1-2 EM params/tables, 3 com, 4 contact points, 5 mass, 6 gravity,
    # 7 generalised mass, 8 circuit columns, 9 sequence columns, 10 scalars, 11-12 friction
    # table, 13-14 supply profile, 15 thermal flags, 16 multiplicity (pads per entry, see
    # _PadGroups).
    return (code, params, tables, np.ascontiguousarray(mech.com_offset, float),
            np.ascontiguousarray(mech.contact_points, float),
            np.ascontiguousarray(mech.mass, float),
            np.ascontiguousarray(mech.gravity, float),
            np.ascontiguousarray(mech.generalized_mass, float), circ,
            seq.actuator_columns(), sc, np.ascontiguousarray(mech.friction_speed, float),
            np.ascontiguousarray(mech.friction_coefficient, float), times, values,
            np.ascontiguousarray(p.thermal_enabled, dtype=np.bool_), np.ones(rig.pads))


_PER_PAD_ENTRIES = (1, 3, 4, 5, 7, 8, 9, 15)  # the model tuple's per-pad arrays (first axis)


def _static_group_keys(model) -> np.ndarray:
    """The per-pad entries of the model tuple that do not change during a run (all but the
    sequence's columns, entry 9), one row per pad: the fixed part of _PadGroups' keys."""
    n = model[5].shape[0]
    return np.column_stack([np.reshape(model[e], (n, -1)).astype(float)
                            for e in _PER_PAD_ENTRIES if e != 9])


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def _group_pads(keys, local, scale, tolerance, group_of, representatives):
    """Pads k and r share a group when keys[k] == keys[r] (NaN equal to NaN) and
    |local[k] - local[r]| <= tolerance × min(scale[k], scale[r]) everywhere; the first pad of a
    group represents it. Returns the number of groups (see _PadGroups)."""
    n = keys.shape[0]
    count = 0
    for k in range(n):
        group_of[k] = -1
    for k in range(n):
        if group_of[k] >= 0:
            continue
        group_of[k] = count
        representatives[count] = k
        for r in range(k + 1, n):
            if group_of[r] >= 0:
                continue
            same = True
            for c in range(keys.shape[1]):
                a, b = keys[k, c], keys[r, c]
                if a != b and not (a != a and b != b):
                    same = False
                    break
            if same:
                for c in range(local.shape[1]):
                    bound = tolerance * min(scale[k, c], scale[r, c])
                    if not abs(local[k, c] - local[r, c]) <= bound:
                        same = False
                        break
            if same:
                group_of[r] = count
        count += 1
    return count


class _PadGroups:
    """Identical pads integrated once. Pads in parallel with equal parameters (every
    per-pad entry of the model tuple, the sequence's actuator columns among them) and equal
    states stay equal: the only coupling, the common resistance, sees their sum. So each group
    of such pads is integrated as one entry of multiplicity m (the supply current, the losses,
    the field's work and the error norm count it m times) and expanded back afterwards: the
    cost of a segment scales with the number of distinct pads, not of pads.

    "Equal states" allows a difference of ``GROUP_TOLERANCE`` times the error-control scale
    (atol + rtol |y|) per state: identical pads settled by the stiff integrator differ by
    rounding (up to 4e-9 of that scale, magnetic_circuit), which the grouping removes; the
    integrator's own error per step is up to the whole scale. Pad 1 always represents group 0
    (the load cell and the summary's pad-1 columns)."""

    def __init__(self, model, y: np.ndarray, atol: np.ndarray, rtol: float,
                 last_contact: np.ndarray, enabled: bool = True,
                 static_keys: np.ndarray | None = None) -> None:
        n = model[5].shape[0]
        if not enabled or n == 1:
            self.pads, self.count, self.active = n, n, False
            return
        index = _index_map(n)
        local = y[index]  # (n, 14)
        scale = atol[index] + rtol * np.abs(local)
        if static_keys is None:
            static_keys = _static_group_keys(model)
        keys = np.column_stack((static_keys, model[9], last_contact))
        group_of = np.empty(n, np.int64)
        representatives = np.empty(n, np.int64)
        count = _group_pads(np.ascontiguousarray(keys), np.ascontiguousarray(local),
                            np.ascontiguousarray(scale), GROUP_TOLERANCE, group_of,
                            representatives)
        self.pads = n
        self.group_of = group_of
        self.representatives = representatives[:count]
        self.count = count
        self.active = self.count < n
        self._index = index
        self._reduced_index = _index_map(self.count)

    def model(self, model):
        """The model tuple of the groups' representatives, with their multiplicities."""
        if not self.active:
            return model
        reps = self.representatives
        entries = list(model)
        for e in _PER_PAD_ENTRIES:
            entries[e] = np.ascontiguousarray(model[e][reps])
        entries[16] = np.bincount(self.group_of, minlength=self.count).astype(float)
        return tuple(entries)

    def reduce_state(self, y: np.ndarray) -> np.ndarray:
        if not self.active:
            return y
        reduced = np.empty(self.count * _NL)
        reduced[self._reduced_index] = y[self._index[self.representatives]]
        return reduced

    def expand_state(self, reduced: np.ndarray, y: np.ndarray) -> None:
        """y (full, in place) <- every pad takes its group's state."""
        if self.active:
            y[self._index] = reduced[self._reduced_index[self.group_of]]

    def reduce_pads(self, values: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(values[self.representatives]) if self.active else values

    def expand_pads(self, reduced: np.ndarray) -> np.ndarray:
        return reduced[self.group_of] if self.active else reduced

    def row_columns(self, thermal: bool) -> np.ndarray | None:
        """Full output row column -> reduced row column (None when not grouped)."""
        if not self.active:
            return None
        g = self.group_of
        per_pad = (5 + 5 * g[:, None] + np.arange(5)).ravel()
        heat = 5 + 5 * self.count + g if thermal else np.zeros(0, int)
        return np.concatenate([np.arange(5), per_pad, heat])


def _watch(seq, t_s: float, in_contact: np.ndarray):
    """What may trigger the sequence's next transition (it confirms with probe)."""
    s = seq.s
    n = seq.pads
    threshold = np.full(n, np.inf)
    watch = np.zeros(4)
    if seq.phase == "contact":
        watch[:3] = 1.0, seq.phase_start_s + s.contact_min_s, s.steady_current_tolerance_per_s
    elif seq.phase == "pull":
        threshold[seq.mode == MODE_FORCE] = s.detachment_gap_m
    elif seq.phase == "lower":
        watch[3] = 1.0
    return watch, threshold, np.ascontiguousarray(in_contact, dtype=np.bool_)


def _observation(rig, model, ws, dy, power, t_s: float, y: np.ndarray) -> Observation:
    """What the sequence sees at (t, y), as simulate's _observe (the current's rate from the
    RHS), from one compiled RHS: its kinematics and contact loads are the kernels Rig.observe
    runs, so the numbers are the same, without the Python passes over the state."""
    _rhs(t_s, y, np.nan, model, ws, dy, power)
    j = rig.slices["j"]
    supply_vector = rig.circuit.supply_vector
    pose, pose_rate, normal = ws[4], ws[5], ws[14]
    return Observation(t_s, pose[:, 1].copy(), pose_rate[:, 1].copy(),
                       np.any(normal > 0.0, axis=1), float(supply_vector @ y[j]),
                       float(supply_vector @ dy[j]))


def run_compiled(rig, state, t_end, voltage, external, recorder, tracker, stop_when_done,
                 reporter):
    """The compiled counterpart of simulate's _run_stiff (same arguments and results)."""
    # The stiff driver's observation (RHS-based current rate) and tolerances.
    from .simulate import absolute_tolerances
    _check_supported(rig, voltage, external)
    sim = rig.cfg.simulation
    seq = rig.sequence
    # What depends on the configuration only (the packed model, tolerances, the pads' fixed
    # group keys) is kept by the rig's parts for the next call with the same configuration;
    # the kernels never write into the model tuple's arrays.
    def configuration_parts():
        model0 = _model_tuple(rig, compiled_em(rig.em))
        return model0, absolute_tolerances(rig), _static_group_keys(model0)

    model, atol, static_keys = (rig._parts.recall("compiled", configuration_parts)
                                if rig.em is rig._parts_em else configuration_parts())
    model = model[:9] + (seq.actuator_columns(),) + model[10:]
    full = rig.pack(state)
    y = np.ascontiguousarray(full[:rig.ode_size])
    energy = full[rig.ode_size:].copy()
    t = state.t_s
    h = 0.0
    max_step = max(sim.output_interval_s * 20, 1e-3)
    stats = np.zeros(7, np.int64)
    totals = np.zeros(7, np.int64)
    peaks = np.array([-np.inf, 0.0, -np.inf, 0.0])
    thermal = bool(recorder.thermal)
    columns = len(recorder.columns)
    room = int(max_step / recorder.interval_s) + 2
    rows_capacity = int(min(max((t_end - t) / recorder.interval_s, 1.0), 4000)) + 2 * room
    last_contact = seq.last_contact_s.astype(float).copy()

    # The sequence's observations (the current's rate) from the compiled RHS: the same
    # numbers as Rig.derivatives to rounding, ~15× cheaper (one per segment start).
    observe = (_workspace(rig.pads, rig.mechanics.contact_points.shape[1]),
               np.empty(y.shape[0]), np.empty(3))

    segments = 0
    group_counts = []  # distinct pads integrated, per segment
    while t < t_end - 1e-12 and not (stop_when_done and seq.finished):
        # Transitions due now (scheduled times, conditions already met at a restart).
        seq.last_contact_s[:] = last_contact
        obs = _observation(rig, model, *observe, t, y)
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
        model = model[:9] + (seq.actuator_columns(),) + model[10:]
        watch, threshold, contact_ref = _watch(seq, t, obs.in_contact)
        groups = _PadGroups(model, y, atol, sim.rtol, last_contact, sim.group_identical_pads,
                            static_keys)
        group_counts.append(groups.count)
        y_segment = groups.reduce_state(y)
        last_segment = groups.reduce_pads(last_contact)
        row_columns = groups.row_columns(thermal)
        rows = np.empty((rows_capacity, columns if row_columns is None else
                         5 + groups.count * (6 if thermal else 5)))
        stats[:] = 0
        try:
            status, t, h, recorder.next_t = _segment(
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
        if stats[_ST_ROWS]:
            rows = rows[:stats[_ST_ROWS]]
            recorder.rows.append(rows if row_columns is None else rows[:, row_columns])
        if status == _EVENT:
            h = min(h, 1e-5)  # the loads may jump at the transition
        if reporter:
            reporter(t, seq.phase)
    seq.last_contact_s[:] = last_contact
    tracker.see_peak(float(peaks[0]), float(peaks[1]))
    if peaks[2] > tracker.peak_load_cell_N:
        tracker.peak_load_cell_N, tracker.t_peak_load_s = float(peaks[2]), float(peaks[3])
    stats_out = {"integrator": "rosenbrock-w (ode23s), compiled", "steps": int(totals[_ST_STEPS]),
                 "rejected_steps": int(totals[_ST_REJECTED]),
                 "rhs_evaluations": int(totals[_ST_RHS]),
                 "jacobian_evaluations": int(totals[_ST_JAC]),
                 "factorizations": int(totals[_ST_FACTOR]), "events": int(totals[_ST_EVENTS]),
                 "segments": segments,
                 "distinct_pads": max(group_counts) if group_counts else rig.pads}
    return rig.unpack(t, np.concatenate((y, energy))), stats_out
