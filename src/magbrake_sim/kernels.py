"""Compiled (numba) kernels of the pad mechanics: the hot path of both integrators.

:class:`magbrake_sim.mechanics.PadMechanics` is the only caller; it documents the physics.
Every kernel loops over pads (and contact points) with plain scalar code, so one call costs a
few microseconds instead of dozens of small numpy operations.
"""
from __future__ import annotations

import numba
import numpy as np

from . import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .tables import search_right

_ACTIVE_SET_ITERATIONS = 6

# Actuator modes of the test sequence (see sequence.py).
MODE_FREE, MODE_FORCE, MODE_SERVO = 0, 1, 2


_SMALL_ANGLE_RAD = 1e-3  # below it cos_sin's Taylor polynomials are exact to rounding


@numba.njit(cache=True, inline="always")
def cos_sin(x):
    """(cos x, sin x). The pads' angles stay at milliradians or below (exactly 0 for a
    symmetric pad on the rail): there Taylor polynomials to x⁸ and x⁷ (truncation below
    x¹⁰/10! and x⁹/9!, 3e-37 and 3e-30 of the value at 1e-3 rad) cost a few multiplications
    instead of two libm calls (a right-hand side takes five angles per pad)."""
    if abs(x) < _SMALL_ANGLE_RAD:
        x2 = x * x
        return (1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40320.0)))),
                x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0)))))
    return np.cos(x), np.sin(x)


# The kernels index (pad, ...) arrays in full instead of taking per-pad views (rot[p],
# arms[p, c]) or allocating scratch: in numba every view and allocation is a reference-count
# pair (atomic operations) per pad and call, a large share of a right-hand side's cost.
@numba.njit(cache=True, inline="always")
def _rotation_into(a, b, g, r, p):
    """R = Rz(γ) Ry(β) Rx(α), written into r[p] (r: (n, 3, 3))."""
    ca, sa = cos_sin(a)
    cb, sb = cos_sin(b)
    cg, sg = cos_sin(g)
    r[p, 0, 0] = cg * cb
    r[p, 0, 1] = cg * sb * sa - sg * ca
    r[p, 0, 2] = cg * sb * ca + sg * sa
    r[p, 1, 0] = sg * cb
    r[p, 1, 1] = sg * sb * sa + cg * ca
    r[p, 1, 2] = sg * sb * ca - cg * sa
    r[p, 2, 0] = -sb
    r[p, 2, 1] = cb * sa
    r[p, 2, 2] = cb * ca


@numba.njit(cache=True, inline="always")
def _face_arm(rot, com_offset, p):
    """Vector from the CoM to pad p's face centre, in the rail frame: −R c."""
    c0, c1, c2 = com_offset[p, 0], com_offset[p, 1], com_offset[p, 2]
    return (-(rot[p, 0, 0] * c0 + rot[p, 0, 1] * c1 + rot[p, 0, 2] * c2),
            -(rot[p, 1, 0] * c0 + rot[p, 1, 1] * c1 + rot[p, 1, 2] * c2),
            -(rot[p, 2, 0] * c0 + rot[p, 2, 1] * c1 + rot[p, 2, 2] * c2))


@numba.njit(cache=True, inline="always")
def _friction(speed, table_speed, table_coefficient):
    last = table_speed.shape[0] - 1
    if speed >= table_speed[last]:
        return table_coefficient[last]
    k = search_right(table_speed, speed) - 1
    t = (speed - table_speed[k]) / (table_speed[k + 1] - table_speed[k])
    return table_coefficient[k] + t * (table_coefficient[k + 1] - table_coefficient[k])


@numba.njit(cache=True)
def rotations(angles, rot_out):
    """R = Rz(γ) Ry(β) Rx(α) of every pad, (n, 3, 3)."""
    for p in range(angles.shape[0]):
        _rotation_into(angles[p, 0], angles[p, 1], angles[p, 2], rot_out, p)


@numba.njit(cache=True, inline="always")
def kinematics(position, angles, velocity, omega, com_offset, points, pose_out, rate_out,
               arms_out, point_velocity_out, rot_out):
    """Face-centre pose and rate (n, 6); contact-point arms from the CoM and their velocities
    (n, k, 3); the pads' rotations (n, 3, 3), which applied_loads takes (the trigonometry is
    the costliest part of the mechanics: done once per evaluation)."""
    n = position.shape[0]
    k = points.shape[1]
    for p in range(n):
        _rotation_into(angles[p, 0], angles[p, 1], angles[p, 2], rot_out, p)
        arm0, arm1, arm2 = _face_arm(rot_out, com_offset, p)
        w0, w1, w2 = omega[p, 0], omega[p, 1], omega[p, 2]
        pose_out[p, 0] = position[p, 0] + arm0
        pose_out[p, 1] = position[p, 1] + arm1
        pose_out[p, 2] = position[p, 2] + arm2
        rate_out[p, 0] = velocity[p, 0] + w1 * arm2 - w2 * arm1
        rate_out[p, 1] = velocity[p, 1] + w2 * arm0 - w0 * arm2
        rate_out[p, 2] = velocity[p, 2] + w0 * arm1 - w1 * arm0
        for i in range(3):
            pose_out[p, 3 + i] = angles[p, i]
            rate_out[p, 3 + i] = omega[p, i]
        for c in range(k):
            local0 = points[p, c, 0] - com_offset[p, 0]
            local1 = points[p, c, 1] - com_offset[p, 1]
            local2 = points[p, c, 2] - com_offset[p, 2]
            for i in range(3):
                arms_out[p, c, i] = (rot_out[p, i, 0] * local0 + rot_out[p, i, 1] * local1
                                     + rot_out[p, i, 2] * local2)
            a0, a1, a2 = arms_out[p, c, 0], arms_out[p, c, 1], arms_out[p, c, 2]
            point_velocity_out[p, c, 0] = velocity[p, 0] + w1 * a2 - w2 * a1
            point_velocity_out[p, c, 1] = velocity[p, 1] + w2 * a0 - w0 * a2
            point_velocity_out[p, c, 2] = velocity[p, 2] + w0 * a1 - w1 * a0


@numba.njit(cache=True, inline="always")
def contact_loads(position, arms, point_velocity, stiffness, damping, table_speed,
                  table_coefficient, force_out, moment_out, normal_out):
    """Penalty contact with friction: total force and moment about the CoM (n, 3), and the
    normal force at each point (n, k)."""
    n, k = arms.shape[0], arms.shape[1]
    for p in range(n):
        for i in range(3):
            force_out[p, i] = 0.0
            moment_out[p, i] = 0.0
        for c in range(k):
            a0, a1, a2 = arms[p, c, 0], arms[p, c, 1], arms[p, c, 2]
            v0, v1, v2 = point_velocity[p, c, 0], point_velocity[p, c, 1], point_velocity[p, c, 2]
            penetration = -(position[p, 1] + a1)
            normal = 0.0
            if penetration > 0.0:
                normal = stiffness * penetration - damping * v1
                if normal < 0.0:
                    normal = 0.0  # a contact never pulls
            normal_out[p, c] = normal
            fx = 0.0
            fz = 0.0
            speed = np.sqrt(v0 * v0 + v2 * v2)
            if normal > 0.0 and speed > 0.0:
                mu = _friction(speed, table_speed, table_coefficient)
                fx = -mu * normal * v0 / speed
                fz = -mu * normal * v2 / speed
            force_out[p, 0] += fx
            force_out[p, 1] += normal
            force_out[p, 2] += fz
            moment_out[p, 0] += a1 * fz - a2 * normal
            moment_out[p, 1] += a2 * fx - a0 * fz
            moment_out[p, 2] += a0 * normal - a1 * fx


@numba.njit(cache=True, inline="always")
def applied_loads(rot, com_offset, mass, gravity, em_force, em_moment, actuator_force,
                  load_out):
    """Magnetic force (at the face centre) and moment, gravity and actuator (+y at the CoM):
    generalised load about the CoM (n, 6); ``rot`` (n, 3, 3) from kinematics or rotations."""
    n = rot.shape[0]
    for p in range(n):
        arm0, arm1, arm2 = _face_arm(rot, com_offset, p)
        f0, f1, f2 = em_force[p, 0], em_force[p, 1], em_force[p, 2]
        for i in range(3):
            load_out[p, i] = em_force[p, i] + mass[p] * gravity[i]
        load_out[p, 1] += actuator_force[p]
        load_out[p, 3] = em_moment[p, 0] + arm1 * f2 - arm2 * f1
        load_out[p, 4] = em_moment[p, 1] + arm2 * f0 - arm0 * f2
        load_out[p, 5] = em_moment[p, 2] + arm0 * f1 - arm1 * f0


@numba.njit(cache=True)
def semi_implicit_step(dt, position, angles, velocity, omega, arms, point_velocity, load,
                       generalized_mass, stiffness, damping, table_speed, table_coefficient,
                       friction_initial_slope, out_position, out_angles, out_velocity, out_omega):
    """u+ = u + dt M⁻¹ (F_ext + F_contact(q+, u+)), q+ = q + dt u+, the contact law linearised
    per point (normal: stiffness and damping; tangential: secant friction damping), its active
    set iterated."""
    n, k = arms.shape[0], arms.shape[1]
    k_eff = stiffness * dt + damping
    jn = np.empty((k, 6))
    jx = np.empty((k, 6))
    jz = np.empty((k, 6))
    penetration = np.empty(k)
    active = np.empty(k, dtype=np.bool_)
    normal_prev = np.empty(k)
    secant = np.empty(k)
    matrix = np.empty((6, 6))
    rhs = np.empty(6)
    u = np.empty(6)
    u_new = np.empty(6)
    for p in range(n):
        for i in range(3):
            u[i] = velocity[p, i]
            u[3 + i] = omega[p, i]
        for c in range(k):
            ax, ay, az = arms[p, c, 0], arms[p, c, 1], arms[p, c, 2]
            jn[c, 0], jn[c, 1], jn[c, 2] = 0.0, -1.0, 0.0
            jn[c, 3], jn[c, 4], jn[c, 5] = az, 0.0, -ax
            jx[c, 0], jx[c, 1], jx[c, 2] = 1.0, 0.0, 0.0
            jx[c, 3], jx[c, 4], jx[c, 5] = 0.0, az, -ay
            jz[c, 0], jz[c, 1], jz[c, 2] = 0.0, 0.0, 1.0
            jz[c, 3], jz[c, 4], jz[c, 5] = ay, -ax, 0.0
            penetration[c] = -(position[p, 1] + ay)
            rate = 0.0
            for i in range(6):
                rate += jn[c, i] * u[i]
            active[c] = penetration[c] + dt * rate > 0.0
            normal_prev[c] = max(stiffness * penetration[c], 0.0) if active[c] else 0.0
            vx, vz = point_velocity[p, c, 0], point_velocity[p, c, 2]
            speed = np.sqrt(vx * vx + vz * vz)
            if speed > 1e-9:
                secant[c] = _friction(speed, table_speed, table_coefficient) / speed
            else:
                secant[c] = friction_initial_slope
        for _ in range(_ACTIVE_SET_ITERATIONS):
            for i in range(6):
                for j in range(6):
                    matrix[i, j] = 0.0
                matrix[i, i] = generalized_mass[p, i]
                rhs[i] = generalized_mass[p, i] * u[i] + dt * load[p, i]
            for c in range(k):
                wt = dt * secant[c] * normal_prev[c]
                wn = dt * k_eff if active[c] else 0.0
                fk = dt * stiffness * penetration[c] if active[c] else 0.0
                for i in range(6):
                    rhs[i] -= fk * jn[c, i]
                    for j in range(6):
                        matrix[i, j] += wn * jn[c, i] * jn[c, j] + wt * (
                            jx[c, i] * jx[c, j] + jz[c, i] * jz[c, j])
            u_new[:] = np.linalg.solve(matrix, rhs)
            changed = False
            for c in range(k):
                rate = 0.0
                for i in range(6):
                    rate += jn[c, i] * u_new[i]
                d_new = penetration[c] + dt * rate
                normal = stiffness * d_new + damping * rate
                now = normal > 0.0 and d_new > 0.0
                if now != active[c]:
                    changed = True
                active[c] = now
                normal_prev[c] = normal if now else 0.0
            if not changed:
                break
        for i in range(3):
            out_velocity[p, i] = u_new[i]
            out_omega[p, i] = u_new[3 + i]
            out_position[p, i] = position[p, i] + dt * u_new[i]
            out_angles[p, i] = angles[p, i] + dt * u_new[3 + i]


@numba.njit(cache=True, inline="always")
def actuator_law(t, gap, gap_rate, columns, omega, stiffness, damping, out):
    """The test sequence's actuator force along +y [N] per pad. ``columns`` (n, 7): mode, ramp
    start force, ramp rate, mode start time, servo goal, A, B. Servo reference: a critically
    damped approach y_t = goal + (A + B τ) e^(−ωτ) from the pad's own gap and velocity
    (bumpless), followed by a spring-damper of the actuator."""
    for k in range(gap.shape[0]):
        mode = int(columns[k, 0])
        if mode == MODE_FORCE:
            out[k] = columns[k, 1] + columns[k, 2] * (t - columns[k, 3])
        elif mode == MODE_SERVO:
            tau = max(t - columns[k, 3], 0.0)
            decay = np.exp(-omega * tau)
            a, b = columns[k, 5], columns[k, 6]
            target = columns[k, 4] + (a + b * tau) * decay
            rate = (b - omega * (a + b * tau)) * decay
            out[k] = stiffness * (target - gap[k]) + damping * (rate - gap_rate[k])
        else:
            out[k] = 0.0


@numba.njit(cache=True)
def actuator_law_rate(t, columns, omega, stiffness, damping, out):
    """∂/∂t of :func:`actuator_law` at a fixed gap and gap rate [N/s] per pad: the ramp's
    rate; for the servo, the spring-damper on the reference's velocity and acceleration
    (τ > 0 side at τ = 0, as a forward difference takes it); 0 when free."""
    for k in range(columns.shape[0]):
        mode = int(columns[k, 0])
        if mode == MODE_FORCE:
            out[k] = columns[k, 2]
        elif mode == MODE_SERVO:
            tau = max(t - columns[k, 3], 0.0)
            decay = np.exp(-omega * tau)
            a, b = columns[k, 5], columns[k, 6]
            c = a + b * tau
            rate = (b - omega * c) * decay
            acceleration = -omega * (2.0 * b - omega * c) * decay
            out[k] = stiffness * rate + damping * acceleration
        else:
            out[k] = 0.0
