"""Pad mechanics (Eqs 8-10): each pad a rigid body with 6 DOF above a fixed rail.

State per pad: centre-of-mass position r [m], small rotation angles θ = (α, β, γ) [rad] about
x, y, z, velocity v [m/s] and angular velocity ω [rad/s]. Small-angle kinematics (θ̇ = ω)
and principal inertias taken in the rail frame: valid while the angles stay well below 0.1
rad, which contact keeps at milliradians. The gyroscopic term ω × Iω is second order and
dropped for the same reason.

Contact (penalty) at the pad face's contact points (default: its four corners): normal force
F_n = K d + c ḋ for penetration d > 0, never pulling (F_n >= 0); tangential friction f(s) F_n
opposing the sliding velocity, s its magnitude, with f(0) = 0 (the paper's Fig. 10 shape);
moment (P_c − O_1) × F_c about the centre of mass (Eq 10). Gravity and the actuator force
(along +y, through the centre of mass) complete the loads.

Two ways to advance it: :meth:`derivatives` (for the stiff integrator) and :meth:`step`
(semi-implicit: contact, contact damping and friction implicit, other loads explicit; stable
at the fixed steps the nodes use).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import kernels
from .config import PadParameters, RigConfig
from .em.base import MagneticState

__all__ = ["PadMechanics", "MechanicalState", "Kinematics", "rotation_matrices"]


def rotation_matrices(theta: np.ndarray) -> np.ndarray:
    """R = Rz(γ) Ry(β) Rx(α) for each row of θ (n, 3) -> (n, 3, 3)."""
    angles = np.ascontiguousarray(np.asarray(theta, float).reshape(-1, 3))
    out = np.empty((angles.shape[0], 3, 3))
    kernels.rotations(angles, out)
    return out


class Kinematics(NamedTuple):
    """One kinematics pass over the pads (see :func:`magbrake_sim.kernels.kinematics`)."""

    pose: np.ndarray  # (n, 6) face centre x, y (the gap), z [m], angles about x, y, z [rad]
    rate: np.ndarray  # (n, 6) its time derivative
    arms: np.ndarray  # (n, k, 3) contact points relative to the CoM, in the rail frame [m]
    point_velocity: np.ndarray  # (n, k, 3) the contact points' velocities [m/s]
    rotation: np.ndarray  # (n, 3, 3) the pads' rotation matrices


@dataclass
class MechanicalState:
    position_m: np.ndarray  # centre of mass (n, 3)
    angles_rad: np.ndarray  # (n, 3)
    velocity_m_s: np.ndarray  # (n, 3)
    angular_velocity_rad_s: np.ndarray  # (n, 3)

    def copy(self) -> "MechanicalState":
        return MechanicalState(self.position_m.copy(), self.angles_rad.copy(),
                               self.velocity_m_s.copy(), self.angular_velocity_rad_s.copy())


class PadMechanics:
    """Rigid-body dynamics of n pads with penalty contact on the rail head (y = 0)."""

    def __init__(self, cfg: RigConfig, pads: list[PadParameters] | None = None) -> None:
        """``pads``: cfg.pad_parameters() when the caller has them already."""
        pads = cfg.pad_parameters() if pads is None else pads
        self.pads = len(pads)
        self.mass = np.array([p.mass_kg for p in pads])
        self.inertia = np.array([p.inertia_kg_m2 for p in pads])
        self.com_offset = np.array([p.centre_of_mass_m for p in pads])  # face centre -> CoM
        points = []
        for p in pads:
            if p.contact_points_m is not None:
                pts = [(x, 0.0, z) for x, z in p.contact_points_m]
            else:
                hx, hz = 0.5 * p.face_length_m, 0.5 * p.face_width_m
                pts = [(hx, 0.0, hz), (hx, 0.0, -hz), (-hx, 0.0, hz), (-hx, 0.0, -hz)]
            points.append(pts)
        if len({len(p) for p in points}) != 1:
            from .errors import ConfigError
            raise ConfigError(f"{cfg.source}: pads: expected the same number of contact points "
                              f"on every pad, found {sorted({len(p) for p in points})}")
        self.contact_points = np.array(points)  # (n, k, 3) from the face centre, pad frame
        m = cfg.mechanics
        self.gravity = np.array(m.gravity_m_s2)
        self.stiffness = m.contact.stiffness_N_per_m
        self.damping = m.contact.damping_N_s_per_m
        self.friction_speed = np.array(m.friction.sliding_speed_m_s)
        self.friction_coefficient = np.array(m.friction.coefficient)
        # Secant slope f(s)/s at s -> 0, for the implicit friction damping.
        self.friction_initial_slope = self.friction_coefficient[1] / self.friction_speed[1]
        self.generalized_mass = np.concatenate([np.repeat(self.mass[:, None], 3, 1),
                                                self.inertia], axis=1)  # (n, 6)

    # -- geometry ------------------------------------------------------------------------
    def initial_state(self) -> MechanicalState:
        """Resting on the rail under gravity alone (static penetration m g / (k K))."""
        n = self.pads
        k = self.contact_points.shape[1]
        weight = -self.mass * self.gravity[1]
        sink = np.maximum(weight, 0.0) / (k * self.stiffness)
        position = self.com_offset.copy()
        position[:, 1] -= sink
        zeros = np.zeros((n, 3))
        return MechanicalState(position, zeros.copy(), zeros.copy(), zeros.copy())

    def kinematics(self, state: MechanicalState) -> Kinematics:
        """Face pose and rate, contact-point arms and velocities, rotations (one pass)."""
        n, k = self.pads, self.contact_points.shape[1]
        pose, rate = np.empty((n, 6)), np.empty((n, 6))
        arms, point_velocity = np.empty((n, k, 3)), np.empty((n, k, 3))
        rot = np.empty((n, 3, 3))
        kernels.kinematics(state.position_m, state.angles_rad, state.velocity_m_s,
                           state.angular_velocity_rad_s, self.com_offset, self.contact_points,
                           pose, rate, arms, point_velocity, rot)
        return Kinematics(pose, rate, arms, point_velocity, rot)

    def face_pose(self, state: MechanicalState) -> tuple[np.ndarray, np.ndarray]:
        """Pose (n, 6) of the face centre (the EM models' input) and its rate (n, 6)."""
        pose, rate = self.kinematics(state)[:2]
        return pose, rate

    def contact_forces(self, state: MechanicalState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contact force and moment about the CoM per pad (n, 3) each, and the normal force
        at each point (n, k)."""
        arms, point_velocity = self.kinematics(state)[2:4]
        return self.contact_loads(state, arms, point_velocity)

    def contact_loads(self, state: MechanicalState, arms: np.ndarray,
                      point_velocity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`contact_forces` from a :meth:`kinematics` pass's arms and point velocities."""
        n, k = self.pads, arms.shape[1]
        force, moment, normal = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, k))
        kernels.contact_loads(state.position_m, arms, point_velocity, self.stiffness,
                              self.damping, self.friction_speed, self.friction_coefficient,
                              force, moment, normal)
        return force, moment, normal

    def applied_loads(self, state: MechanicalState, magnetic: MagneticState,
                      actuator_force_N: np.ndarray, rot: np.ndarray | None = None) -> np.ndarray:
        """Generalised load (n, 6) about the CoM from magnetics, gravity and actuator; ``rot``
        (n, 3, 3): the pads' rotations if already computed (the kinematics gives them)."""
        load = np.empty((self.pads, 6))
        if rot is None:
            rot = np.empty((self.pads, 3, 3))
            kernels.rotations(np.ascontiguousarray(state.angles_rad), rot)
        kernels.applied_loads(rot, self.com_offset, self.mass, self.gravity,
                              np.ascontiguousarray(magnetic.force_N),
                              np.ascontiguousarray(magnetic.moment_Nm),
                              np.ascontiguousarray(actuator_force_N, dtype=float), load)
        return load

    # -- dynamics ------------------------------------------------------------------------
    def derivatives(self, state: MechanicalState, magnetic: MagneticState,
                    actuator_force_N: np.ndarray, kinematics: Kinematics | None = None):
        """(ṙ, θ̇, v̇, ω̇) for the stiff integrator."""
        if kinematics is None:
            kinematics = self.kinematics(state)
        _, _, arms, point_velocity, rot = kinematics
        load = self.applied_loads(state, magnetic, actuator_force_N, rot)
        contact_force, contact_moment, _ = self.contact_loads(state, arms, point_velocity)
        load[:, :3] += contact_force
        load[:, 3:] += contact_moment
        accel = load / self.generalized_mass
        return (state.velocity_m_s, state.angular_velocity_rad_s, accel[:, :3], accel[:, 3:])

    def step(self, dt_s: float, state: MechanicalState, magnetic: MagneticState,
             actuator_force_N: np.ndarray) -> MechanicalState:
        """Semi-implicit Euler (see :func:`kernels.semi_implicit_step`)."""
        _, _, arms, point_velocity, rot = self.kinematics(state)
        load = self.applied_loads(state, magnetic, actuator_force_N, rot)
        n = self.pads
        out = MechanicalState(np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
                              np.empty((n, 3)))
        kernels.semi_implicit_step(dt_s, state.position_m, state.angles_rad, state.velocity_m_s,
                                   state.angular_velocity_rad_s, arms, point_velocity, load,
                                   self.generalized_mass, self.stiffness, self.damping,
                                   self.friction_speed, self.friction_coefficient,
                                   self.friction_initial_slope, out.position_m, out.angles_rad,
                                   out.velocity_m_s, out.angular_velocity_rad_s)
        return out

    def in_contact(self, state: MechanicalState) -> np.ndarray:
        _, _, normal = self.contact_forces(state)
        return np.any(normal > 0.0, axis=1)
