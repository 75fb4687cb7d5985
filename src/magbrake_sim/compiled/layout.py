"""The compiled integrator's packed data, by name: the model every kernel reads
(:class:`Model`, built by :func:`model_tuple`), the right-hand side's work arrays
(:class:`Workspace`), the state vector's layout and the small arrays' indices. Both named
tuples cross from Python into compiled code as plain tuples (:func:`packed`,
:func:`work_arrays`) and are named again inside.

The state vector y is Rig's packed layout for pads in parallel (m = n branches): blocks of n
currents, n temperatures, then 3 n positions, 3 n angles, 3 n velocities, 3 n angular
velocities (pad-major inside each block). A pad's 14 local states are numbered as their
blocks: local state ``LS_POSITION + a`` is component a of the position, whose block starts at
``LS_POSITION * n``, and so on (see :func:`global_index`).
"""
from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..circuit import (
    PAD_ALPHA,
    PAD_AMBIENT,
    PAD_CIRCUIT,
    PAD_HEAT_CAPACITY,
    PAD_R20,
    PAD_THERMAL,
    PAD_THERMAL_RESISTANCE,
)
from ..em.magnetic_circuit import GUESS_COLUMNS, OUT_COLUMNS

# -- the state vector ------------------------------------------------------------------------
NL = 14  # local states per pad
LS_CURRENT, LS_TEMPERATURE, LS_POSITION, LS_ANGLES, LS_VELOCITY, LS_OMEGA = 0, 1, 2, 5, 8, 11
REDUCED = 8  # unknowns of a pad's W solve once its positions are eliminated: j, T, v, ω


@numba.njit(cache=True, inline="always", error_model="numpy")
def global_index(n, k, ls):
    """Index in y of pad k's local state ls (n pads)."""
    if ls < LS_POSITION:
        return ls * n + k
    return (LS_POSITION * n + 3 * n * ((ls - LS_POSITION) // 3) + 3 * k
            + (ls - LS_POSITION) % 3)


@numba.njit(cache=True, error_model="numpy")
def index_map(n):
    """global_index of every pad's local states, (n, NL), looked up in the solves."""
    index = np.empty((n, NL), np.int64)
    for k in range(n):
        for ls in range(NL):
            index[k, ls] = global_index(n, k, ls)
    return index


# -- the EM kernels' output columns read here (layout: em/magnetic_circuit.circuit_packed) --
EM_INDUCTANCE = 1  # incremental inductance ∂ψ/∂i [H]
EM_DPSI_DPOSE = 2  # 6 columns: ∂ψ/∂(pose) (the motional EMF's factors)
EM_FORCE = 8  # 6 columns: the generalised force (3 forces [N], then 3 moments [N m])
EM_FORCE_Y = EM_FORCE + 1  # the force along y (the pull on the pad)
EM_MOMENT = EM_FORCE + 3

# -- the circuit's per-pad columns (Model.circuit: circuit.SupplyCircuit.pad_table's rows) ---
CIRCUIT_R20, CIRCUIT_ALPHA, CIRCUIT_THERMAL = PAD_R20, PAD_ALPHA, PAD_THERMAL
CIRCUIT_HEAT_CAPACITY, CIRCUIT_THERMAL_RESISTANCE = PAD_HEAT_CAPACITY, PAD_THERMAL_RESISTANCE
CIRCUIT_AMBIENT = PAD_AMBIENT

# -- small arrays --------------------------------------------------------------------------
POWER_SUPPLY, POWER_LOSS, POWER_FIELD = range(3)  # power [W] and the energies' integrals [J]
PEAK_SUPPLY, PEAK_SUPPLY_T, PEAK_LOAD, PEAK_LOAD_T = range(4)  # peaks: value, time
# What the sequence may react to (driver.watch): the steady-current check, its earliest
# time and relative tolerance [1/s], and whether a contact change is watched.
WATCH_STEADY, WATCH_STEADY_FROM, WATCH_STEADY_TOLERANCE, WATCH_CONTACT = range(4)
# The LU in use: its step size, Jacobian count, Sherman–Morrison denominator.
FACTORED_H, FACTORED_JACOBIAN, FACTORED_DENOMINATOR = range(3)
# Integer statistics of a segment.
(ST_STEPS, ST_REJECTED, ST_RHS, ST_JAC, ST_EVENTS, ST_ROWS, ST_FACTOR) = range(7)
STATISTICS = 7
# Statuses of a segment.
REACHED, EVENT, CONTINUE = 0, 1, 2

# -- output rows (the columns of simulate's recorder) ----------------------------------------
ROW_T, ROW_VOLTAGE, ROW_SUPPLY, ROW_LOAD_CELL, ROW_GAP = range(5)
ROW_PADS = 5  # first per-pad column; PAD_COLUMNS per pad, then the temperatures
PAD_CURRENT, PAD_GAP, PAD_EM_FORCE, PAD_CONTACT_FORCE, PAD_LOAD_CELL = range(5)
PAD_COLUMNS = 5
# The non-state per-pad row values (rows.row_values): gap, EM, contact and actuator forces.
VALUES = 4


class Model(NamedTuple):
    """Everything the compiled right-hand side reads. Per-pad arrays have the pads (or the
    groups' representatives, with ``multiplicity``) on their first axis: PER_PAD_FIELDS.

    It crosses from Python into compiled code as a plain tuple (:func:`packed`; numba's
    dispatcher types a named tuple field by field in Python, a plain one in C) and is named
    again inside (:func:`unpacked`, free)."""

    em_code: int  # which EM kernel (driver.compiled_em)
    em_params: np.ndarray  # (n, ...) the model's per-pad parameters
    em_tables: np.ndarray  # shared by every pad
    com_offset: np.ndarray  # (n, 3) [m]
    contact_points: np.ndarray  # (n, k, 3) [m]
    mass: np.ndarray  # (n,) [kg]
    gravity: np.ndarray  # (3,) [m/s²]
    generalized_mass: np.ndarray  # (n, 6) [kg, kg m²]
    circuit: np.ndarray  # (n, 6) CIRCUIT_* columns
    sequence: np.ndarray  # (n, 7) the actuator's columns (TestSequence.actuator_columns)
    friction_speed: np.ndarray  # friction table: slip speed [m/s]
    friction_coefficient: np.ndarray  # and coefficient
    profile_t: np.ndarray  # supply profile: times [s]
    profile_v: np.ndarray  # and voltages [V]
    thermal: np.ndarray  # (n,) bool: the pad's winding heats
    multiplicity: np.ndarray  # (n,) pads each entry stands for (groups.PadGroups)
    common_resistance_ohm: float
    current_limit_A: float
    contact_stiffness_N_per_m: float
    contact_damping_N_s_per_m: float
    servo_bandwidth_rad_s: float
    lift_stiffness_N_per_m: float
    lift_damping_N_s_per_m: float
    profile_kind: int  # circuit.PROFILE_*


def packed(model: Model) -> tuple:
    """The model as the plain tuple the compiled entry points take."""
    return tuple(model)


@numba.njit(cache=True, inline="always", error_model="numpy")
def unpacked(model):
    """:func:`packed`'s tuple named again, inside compiled code."""
    return Model(*model)


# Per-pad fields (groups.group_pads compares them, groups.representatives_model selects them).
PER_PAD_FIELDS = ("em_params", "com_offset", "contact_points", "mass", "generalized_mass",
                  "circuit", "sequence", "thermal")


def model_tuple(rig, em: tuple[int, np.ndarray, np.ndarray]) -> Model:
    """The rig packed for the kernels; the sequence's columns are refreshed per segment."""
    mech, circuit, seq = rig.mechanics, rig.circuit, rig.sequence
    p = circuit.params
    circ = np.ascontiguousarray(circuit.pad_table[:PAD_CIRCUIT].T)
    kind, times, values = circuit.profile.table
    s = seq.s
    code, params, tables = em
    return Model(code, params, tables, np.ascontiguousarray(mech.com_offset, float),
                 np.ascontiguousarray(mech.contact_points, float),
                 np.ascontiguousarray(mech.mass, float),
                 np.ascontiguousarray(mech.gravity, float),
                 np.ascontiguousarray(mech.generalized_mass, float), circ,
                 seq.actuator_columns(), np.ascontiguousarray(mech.friction_speed, float),
                 np.ascontiguousarray(mech.friction_coefficient, float), times, values,
                 np.ascontiguousarray(p.thermal_enabled, dtype=np.bool_), np.ones(rig.pads),
                 float(p.common_resistance_ohm), float(circuit.limit_A), float(mech.stiffness),
                 float(mech.damping), float(s.servo_bandwidth_rad_s),
                 float(s.lift_stiffness_N_per_m), float(s.lift_damping_N_s_per_m), int(kind))


class Workspace(NamedTuple):
    """The right-hand side's buffers for n pads with k contact points each."""

    position: np.ndarray  # (n, 3) the state's blocks, per pad
    angles: np.ndarray  # (n, 3)
    velocity: np.ndarray  # (n, 3)
    omega: np.ndarray  # (n, 3)
    pose: np.ndarray  # (n, 6) face pose and its rate (kernels.kinematics)
    pose_rate: np.ndarray  # (n, 6)
    arms: np.ndarray  # (n, k, 3) contact points' arms and velocities
    point_velocity: np.ndarray  # (n, k, 3)
    em_out: np.ndarray  # (n, OUT_COLUMNS) the EM kernel's answer (EM_* columns)
    em_guess: np.ndarray  # (n, GUESS_COLUMNS) its warm start
    actuator: np.ndarray  # (n,) actuator force [N]
    load: np.ndarray  # (n, 6) applied generalised load
    contact_force: np.ndarray  # (n, 3)
    contact_moment: np.ndarray  # (n, 3)
    normal: np.ndarray  # (n, k) normal force per contact point [N]
    current: np.ndarray  # (n,) pad currents [A]
    emf: np.ndarray  # (n,) motional EMF [V]
    current_rate: np.ndarray  # (n,) dj/dt
    temperature_rate: np.ndarray  # (n,) dT/dt
    em_force: np.ndarray  # (n, 3)
    em_moment: np.ndarray  # (n, 3)
    rotation: np.ndarray  # (n, 3, 3)


@numba.njit(cache=True, error_model="numpy")
def work_arrays(n, k):
    """A Workspace's arrays as a plain tuple (what Python holds and passes back: see Model)."""
    return (np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)),
            np.empty((n, 6)), np.empty((n, 6)), np.empty((n, k, 3)), np.empty((n, k, 3)),
            np.zeros((n, OUT_COLUMNS)), np.zeros((n, GUESS_COLUMNS)), np.empty(n),
            np.empty((n, 6)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, k)),
            np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty((n, 3)),
            np.empty((n, 3)), np.empty((n, 3, 3)))


@numba.njit(cache=True, inline="always", error_model="numpy")
def workspace(n, k):
    """A Workspace for n pads with k contact points each."""
    return Workspace(*work_arrays(n, k))
