"""The compiled right-hand side, its block Jacobian and ∂f/∂t.

Reference counting: numba increments and decrements the count of every array a function holds
(its arguments, the members of the Model and Workspace tuples, every view), with an atomic
operation each, unless its pruning pass can pair them up. So the functions called per step or
per RHS allocate nothing and are compiled without the runtime (``_nrt=False``: no counting at
all; an allocation in them fails to compile), the step loop (segment.advance) among them; only
the functions that allocate (segment.segment, its work arrays once per call, and
segment.observe) keep it. The arrays are owned by their caller for the whole call.
``error_model="numpy"``: a division by zero gives inf/NaN, which the error norm rejects (a NaN
step ends in a SolverError), instead of raising (the raise paths also defeat the pruning).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..circuit import foldback, parallel_rates, profile_rate, profile_value
from ..em.analytic import lumped_packed, table_packed
from ..em.flux_map_kernel import flux_map_packed
from ..em.magnetic_circuit import circuit_packed
from ..kernels import actuator_law, actuator_law_rate, applied_loads, contact_loads, kinematics
from .layout import (
    CIRCUIT_ALPHA,
    CIRCUIT_AMBIENT,
    CIRCUIT_HEAT_CAPACITY,
    CIRCUIT_R20,
    CIRCUIT_THERMAL_RESISTANCE,
    EM_DPSI_DPOSE,
    EM_FORCE,
    EM_INDUCTANCE,
    EM_MOMENT,
    LS_ANGLES,
    LS_OMEGA,
    LS_POSITION,
    LS_TEMPERATURE,
    LS_VELOCITY,
    NL,
    POWER_FIELD,
    POWER_LOSS,
    POWER_SUPPLY,
    ST_JAC,
    ST_RHS,
    global_index,
)

__all__ = ["EM_FLUX_MAP", "EM_LUMPED", "EM_MAGNETIC_CIRCUIT", "EM_TABLE", "actuator", "copy1",
           "copy2", "em", "geometry", "jacobian", "loads", "rhs", "time_derivative"]

# The kernel codes of the EM models (driver.compiled_em).
EM_MAGNETIC_CIRCUIT, EM_LUMPED, EM_TABLE, EM_FLUX_MAP = range(4)


@numba.njit(cache=True, inline="always", error_model="numpy")
def em(code, current, pose, params, tables, guess, out):
    if code == EM_MAGNETIC_CIRCUIT:
        circuit_packed(current, pose, params, tables, guess, out)
    elif code == EM_LUMPED:
        lumped_packed(current, pose, params, tables, guess, out)
    elif code == EM_TABLE:
        table_packed(current, pose, params, tables, guess, out)
    else:
        flux_map_packed(current, pose, params, tables, guess, out)


@numba.njit(cache=True, inline="always", error_model="numpy")
def actuator(t, gap, gap_rate, model, out):
    """The sequence's actuator law for the segment's modes (the one kernel both use)."""
    actuator_law(t, gap, gap_rate, model.sequence, model.servo_bandwidth_rad_s,
                 model.lift_stiffness_N_per_m, model.lift_damping_N_s_per_m, out)


@numba.njit(cache=True, inline="always", error_model="numpy")
def geometry(y, model, ws):
    """State -> pose, rate and contact loads in ``ws`` (no EM); returns Σ j."""
    n = ws.pose.shape[0]
    multiplicity = model.multiplicity
    supply = 0.0
    for k in range(n):
        ws.current[k] = y[k]
        supply += multiplicity[k] * y[k]
        for a in range(3):
            ws.position[k, a] = y[LS_POSITION * n + 3 * k + a]
            ws.angles[k, a] = y[LS_ANGLES * n + 3 * k + a]
            ws.velocity[k, a] = y[LS_VELOCITY * n + 3 * k + a]
            ws.omega[k, a] = y[LS_OMEGA * n + 3 * k + a]
    kinematics(ws.position, ws.angles, ws.velocity, ws.omega, model.com_offset,
               model.contact_points, ws.pose, ws.pose_rate, ws.arms, ws.point_velocity,
               ws.rotation)
    contact_loads(ws.position, ws.arms, ws.point_velocity, model.contact_stiffness_N_per_m,
                  model.contact_damping_N_s_per_m, model.friction_speed,
                  model.friction_coefficient, ws.contact_force, ws.contact_moment, ws.normal)
    return supply


@numba.njit(cache=True, inline="always", error_model="numpy")
def loads(t, y, model, ws):
    """Pose, rate, contact loads, EM output and actuator force at (t, y) in ``ws``."""
    supply = geometry(y, model, ws)
    em(model.em_code, ws.current, ws.pose, model.em_params, model.em_tables, ws.em_guess,
       ws.em_out)  # updates the warm start
    actuator(t, ws.pose[:, 1], ws.pose_rate[:, 1], model, ws.actuator)
    return supply


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def rhs(t, y, frozen_supply, model, ws, dy, power):
    """dy/dt (ODE part) and power (POWER_*: supply power, loss, field's mechanical power) at
    (t, y). With a finite ``frozen_supply`` the common-resistance drop uses it instead of Σ j
    (block Jacobian). Leaves pose, rate, EM output, actuator and contact loads in ``ws``."""
    multiplicity, circ = model.multiplicity, model.circuit
    emout, rate = ws.em_out, ws.pose_rate
    n = ws.pose.shape[0]
    supply = loads(t, y, model, ws)
    if not math.isnan(frozen_supply):
        supply = frozen_supply
    mech_power = 0.0
    for k in range(n):
        e = 0.0
        for q in range(6):
            e += emout[k, EM_DPSI_DPOSE + q] * rate[k, q]
            mech_power += multiplicity[k] * emout[k, EM_FORCE + q] * rate[k, q]
        ws.emf[k] = e
        for a in range(3):
            ws.em_force[k, a] = emout[k, EM_FORCE + a]
            ws.em_moment[k, a] = emout[k, EM_MOMENT + a]
    set_v = profile_value(model.profile_kind, model.profile_t, model.profile_v, t)
    supply_power, loss = parallel_rates(
        set_v, supply, model.common_resistance_ohm, model.current_limit_A, ws.current,
        y[n:LS_POSITION * n], emout[:, EM_INDUCTANCE], ws.emf, circ[:, CIRCUIT_R20],
        circ[:, CIRCUIT_ALPHA], model.thermal, circ[:, CIRCUIT_HEAT_CAPACITY],
        circ[:, CIRCUIT_THERMAL_RESISTANCE], circ[:, CIRCUIT_AMBIENT], multiplicity,
        ws.current_rate, ws.temperature_rate)
    applied_loads(ws.rotation, model.com_offset, model.mass, model.gravity, ws.em_force,
                  ws.em_moment, ws.actuator, ws.load)
    load, gen_mass = ws.load, model.generalized_mass
    for k in range(n):
        dy[k] = ws.current_rate[k]
        dy[n + k] = ws.temperature_rate[k]
        for a in range(3):
            dy[LS_POSITION * n + 3 * k + a] = ws.velocity[k, a]
            dy[LS_ANGLES * n + 3 * k + a] = ws.omega[k, a]
            dy[LS_VELOCITY * n + 3 * k + a] = (load[k, a] + ws.contact_force[k, a]) \
                / gen_mass[k, a]
            dy[LS_OMEGA * n + 3 * k + a] = (load[k, 3 + a] + ws.contact_moment[k, a]) \
                / gen_mass[k, 3 + a]
    power[POWER_SUPPLY] = supply_power
    power[POWER_LOSS] = loss
    power[POWER_FIELD] = mech_power


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def copy1(dst, src):
    """dst[:] = src for 1-D arrays (a slice assignment may copy the source to a temporary:
    an allocation per call)."""
    for i in range(dst.shape[0]):
        dst[i] = src[i]


@numba.njit(cache=True, inline="always", error_model="numpy", _nrt=False)
def copy2(dst, src):
    """dst[:] = src for 2-D arrays (see copy1)."""
    for i in range(dst.shape[0]):
        for j in range(dst.shape[1]):
            dst[i, j] = src[i, j]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def time_derivative(t, model, inductance, rate, dfdt):
    """dfdt = ∂f/∂t at (t, y), exactly: only the supply set-point and the actuator law depend
    on t explicitly, so ∂(dj_k/dt)/∂t = (dV/dt) / L_k (the fold-back droop has ∂V/∂V_set = 1)
    and ∂(dv_y,k/dt)/∂t = (∂F_act,k/∂t) / m_k, nothing else. ``inductance`` (n,): L_k at
    (t, y); ``rate`` (n,): scratch for the actuator's rate."""
    n = inductance.shape[0]
    dfdt[:] = 0.0
    voltage_rate = profile_rate(model.profile_kind, model.profile_t, model.profile_v, t)
    actuator_law_rate(t, model.sequence, model.servo_bandwidth_rad_s, model.lift_stiffness_N_per_m,
                      model.lift_damping_N_s_per_m, rate)
    for k in range(n):
        dfdt[k] = voltage_rate / inductance[k]
        dfdt[LS_VELOCITY * n + 3 * k + 1] = rate[k] / model.generalized_mass[k, 1]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def jacobian(t, y, f0, atol, model, ws, jac, coupling, dfdt, scratch, fs, power, inductance,
             stats):
    """Per-pad block Jacobian by forward differences (each local column perturbed on every
    pad at once: pads are coupled only through Σ j, held fixed here and restored exactly as
    the rank-1 ``coupling`` −∂ḋj_k/∂I_s·… = (R_c + fold-back slope)/L_k), and ∂f/∂t;
    ``inductance`` gets L_k at (t, y)."""
    n = jac.shape[0]
    multiplicity = model.multiplicity
    supply = 0.0
    for k in range(n):
        supply += multiplicity[k] * y[k]
    eps = math.sqrt(np.finfo(np.float64).eps)
    thermal = False
    for k in range(n):
        thermal = thermal or model.thermal[k]
    for ls in range(NL):
        if ls == LS_TEMPERATURE and not thermal:
            # No pad heats: the temperatures are constants (their rows of J and of every
            # right-hand side of W's solves are zero), so their column never acts.
            for k in range(n):
                for r in range(NL):
                    jac[k, r, LS_TEMPERATURE] = 0.0
            continue
        copy1(scratch, y)
        for k in range(n):
            i = global_index(n, k, ls)
            step = eps * max(abs(y[i]), atol[i] * 1e3)
            scratch[i] = y[i] + step
        rhs(t, scratch, supply, model, ws, fs, power)
        stats[ST_RHS] += 1
        for k in range(n):
            i = global_index(n, k, ls)
            step = scratch[i] - y[i]  # the representable step
            for r in range(NL):
                jac[k, r, ls] = (fs[global_index(n, k, r)] - f0[global_index(n, k, r)]) / step
    slope = model.common_resistance_ohm + foldback(0.0, supply, model.current_limit_A)[1]
    # Base evaluation again: leaves ws (inductance, warm start) at (t, y).
    rhs(t, y, np.nan, model, ws, f0, power)
    stats[ST_RHS] += 1
    for k in range(n):
        coupling[k] = slope / ws.em_out[k, EM_INDUCTANCE]
        inductance[k] = ws.em_out[k, EM_INDUCTANCE]
    time_derivative(t, model, inductance, fs, dfdt)
    stats[ST_JAC] += 1

