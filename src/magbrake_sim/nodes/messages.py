"""The rig's state as messages: one builder per message type, shared by the graph's nodes and the
single-node real-time rig, so that both layouts publish the same fields from the same core
objects. Each fills a message in place (one of a :class:`.common.MessageRing`, or a fresh one)."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from magbrake_msgs.msg import CircuitState, PadState, SequenceStatus

from ..circuit import SupplyCircuit
from ..mechanics import MechanicalState, PadMechanics
from ..sequence import TestSequence
from .common import farray, set_stamp, stamp_of
from .topics import RAIL_FRAME, pad_frame

try:  # the ros-* wheels have no tf2_msgs; magbrake_msgs' pip build supplies it when missing
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - without it there is simply no /tf
    TFMessage = None

__all__ = ["KELVIN_OFFSET", "fill_circuit_state", "fill_pad_state", "sequence_status",
           "transforms", "quaternion_of", "TFMessage"]

KELVIN_OFFSET = 273.15  # the core works in °C, the messages in K


def _set_time(stamp: Any, t_ns: int) -> None:
    stamp.sec, stamp.nanosec = int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000)


def fill_circuit_state(msg: Any, circuit: SupplyCircuit, tick: int, t_ns: int,
                       set_voltage_V: float, branch_current_A: np.ndarray,
                       temperature_C: np.ndarray, command_stamp_ns: int = 0,
                       seq: Callable[[Any], Any] = farray) -> CircuitState:
    """The circuit's state at tick ``tick`` after a step with ``set_voltage_V`` applied, into a
    CircuitState (``seq`` = farray) or a :func:`.cdr.blank` namespace (``seq`` = np.asarray,
    for :class:`.cdr.CdrWriter`)."""
    supply = float(circuit.supply_current(branch_current_A))
    msg.tick = tick
    msg.supply_voltage_v = circuit.effective_supply_voltage(set_voltage_V, supply)
    msg.ammeter_current_a = supply
    msg.pad_current_a = seq(circuit.pad_currents(branch_current_A))
    msg.winding_temperature_k = seq(temperature_C + KELVIN_OFFSET)
    msg.winding_resistance_ohm = seq(circuit.resistance_ohm(temperature_C))
    set_stamp(msg.header, t_ns)
    _set_time(msg.command_stamp, command_stamp_ns)
    return msg


def fill_pad_state(msg: Any, mechanics: PadMechanics, tick: int, t_ns: int,
                   state: MechanicalState, actuator_force_N: np.ndarray,
                   command_stamp_ns: int = 0, seq: Callable[[Any], Any] = farray
                   ) -> tuple[PadState, np.ndarray, np.ndarray]:
    """The pads' state at tick ``tick`` (into a message or a namespace, as
    :func:`fill_circuit_state`); also returns their face pose and rate (n, 6)."""
    pose, rate = mechanics.face_pose(state)
    contact, _, normal = mechanics.contact_forces(state)
    msg.tick = tick
    msg.pose, msg.twist, msg.gap_m = seq(pose), seq(rate), seq(pose[:, 1])
    msg.contact_force_n, msg.actuator_force_n = seq(contact), seq(actuator_force_N)
    msg.in_contact = np.any(normal > 0.0, axis=1).tolist()
    set_stamp(msg.header, t_ns)
    msg.header.frame_id = RAIL_FRAME
    _set_time(msg.command_stamp, command_stamp_ns)
    return msg, pose, rate


def sequence_status(sequence: TestSequence, tick: int, t_ns: int,
                    phase: str | None = None) -> SequenceStatus:
    """The test sequence's phase, log and detachments so far (``phase`` overrides its phase,
    e.g. "off")."""
    d = sequence.detachments
    msg = SequenceStatus(
        tick=tick, phase=sequence.phase if phase is None else phase,
        cycles_completed=sequence.cycle, finished=sequence.finished,
        detachment_pad=[x.pad for x in d], detachment_cycle=[x.cycle for x in d],
        detachment_time_s=farray([x.t_s for x in d]),
        detachment_force_n=farray([x.load_cell_N for x in d]),
        phase_time_s=farray([t for t, _ in sequence.phase_log]),
        phase_name=[p for _, p in sequence.phase_log])
    msg.header.stamp = stamp_of(t_ns)
    return msg


def quaternion_of(alpha: float, beta: float, gamma: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of R = Rz(γ) Ry(β) Rx(α), the core's rotation convention."""
    import math

    ca, sa = math.cos(alpha / 2), math.sin(alpha / 2)
    cb, sb = math.cos(beta / 2), math.sin(beta / 2)
    cg, sg = math.cos(gamma / 2), math.sin(gamma / 2)
    return (sa * cb * cg - ca * sb * sg, ca * sb * cg + sa * cb * sg,
            ca * cb * sg - sa * sb * cg, ca * cb * cg + sa * sb * sg)


def transforms(pose: np.ndarray, t_ns: int, pad_x_m: Callable[[int], float]) -> Any:
    """/tf of every pad (rail -> pad_k) at face pose ``pose`` (n, 6); ``pad_x_m(k)`` places pad
    k along the rail (display)."""
    out = []
    for k in range(pose.shape[0]):
        tf = TransformStamped()
        tf.header.stamp = stamp_of(t_ns)
        tf.header.frame_id = RAIL_FRAME
        tf.child_frame_id = pad_frame(k)
        tf.transform.translation.x = float(pose[k, 0]) + pad_x_m(k)
        tf.transform.translation.y = float(pose[k, 1])
        tf.transform.translation.z = float(pose[k, 2])
        q = quaternion_of(*pose[k, 3:6])
        tf.transform.rotation.x, tf.transform.rotation.y = q[0], q[1]
        tf.transform.rotation.z, tf.transform.rotation.w = q[2], q[3]
        out.append(tf)
    return TFMessage(transforms=out)
