"""``pad_dynamics``: the pads as rigid bodies on the rail (the core's PadMechanics), all n pads.

Tick n: ``PadMechanics.step`` from the state of tick n-1 with the magnetic state of tick n-1
(force and moment at the currents and pose of tick n-1, /magbrake/em/state) and the actuator
command of tick n-1, as ``Rig.step`` does. Publishes the pads' state, their poses on /tf
(rail -> pad_k, at ``tf_rate_hz`` of simulation time) and their shapes as markers.

Actuator commands are validated as the supply's (supply_circuit.CommandInput: limits in force
when set, frame empty or ``rail``, stamps); the actuators are zeroed, and /diagnostics says
ERROR, when the watchdog trips (real time, latest mode) or the clock faults.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from visualization_msgs.msg import Marker, MarkerArray

from magbrake_msgs.msg import ActuatorCommand, MagneticState, PadState

from ..em.base import MagneticState as CoreMagneticState
from ..mechanics import PadMechanics
from .commands import CommandGate
from .common import (
    DiagnosticsReporter,
    MessageRing,
    ParamSpec,
    Participant,
    declare,
    load_rig_config,
    magnetic_from_msg,
    spin_node,
)
from .messages import TFMessage, fill_pad_state, quaternion_of, transforms
from .qos import qos_of
from .supply_circuit import (
    COMMAND_PARAMS,
    WARM_UP_DT_S,
    CommandInput,
    validate_command_params,
)
from .topics import ACTUATOR_COMMAND, MAGNETIC_STATE, MARKERS, PAD_STATE, RAIL_FRAME, TF, pad_frame

__all__ = ["PadDynamicsNode", "main", "quaternion_of"]

PAD_HEIGHT_M = 0.12  # marker height of a pad (display only)
RAIL_HEAD_HEIGHT_M = 0.05  # marker height of the rail head (display only)
RAIL_LENGTH_M = 3.0  # marker length of the rail (display only)

PARAMS = [
    ParamSpec("config_file", "", "rig configuration YAML ('' = default)", read_only=True),
    ParamSpec("max_actuator_force_n", 5e4, "largest accepted actuator force command, either "
              "direction [N]", 0.0, 1e7),
    ParamSpec("pad_spacing_m", 0.2, "display: distance between neighbouring pads along the "
              "rail in /tf and the markers [m]", 0.0, 10.0),
    ParamSpec("tf_rate_hz", 50.0, "rate of /tf in simulation time [Hz]; 0 disables", 0.0, 1e4),
    *COMMAND_PARAMS,
]


class PadDynamicsNode(Participant):
    """Adapter over magbrake_sim.mechanics.PadMechanics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("pad_dynamics", **kwargs)
        self.p = declare(self, PARAMS, validate_command_params)
        cfg = load_rig_config(self.p["config_file"])
        self.mechanics = PadMechanics(cfg)
        self.pad_params = cfg.pad_parameters()
        self.n = self.mechanics.pads
        self.state = self.mechanics.initial_state()
        limit = self.p["max_actuator_force_n"]
        gate = CommandGate("actuator_force", -limit, limit, held=np.zeros(self.n),
                           length=self.n, frame=RAIL_FRAME)
        self.safe = np.zeros(self.n)  # the actuators' safe state: no force
        self.command = CommandInput(
            self, gate, self.p, lambda m: m.force_n, "command",
            limits=lambda p: (-p["max_actuator_force_n"], p["max_actuator_force_n"]),
            safe=lambda: self.safe)
        self.subscribe_decoded(ActuatorCommand, ACTUATOR_COMMAND, self.command.offer)
        self.add_input("magnetic", MagneticState, MAGNETIC_STATE)
        self.pub = self.create_publisher(PadState, PAD_STATE.name, qos_of(PAD_STATE))
        self.messages = MessageRing(PadState)
        self._pose = np.zeros((self.n, 6))  # of the newest tick computed, for /tf
        self.tf_pub = None if TFMessage is None else self.create_publisher(
            TFMessage, TF.name, qos_of(TF))
        self.markers_pub = self.create_publisher(MarkerArray, MARKERS.name, qos_of(MARKERS))
        self._next_tf_ns = 0
        self._publish_markers()
        self.diagnostics = DiagnosticsReporter(self, "magbrake pad dynamics", self._diagnostics)
        if TFMessage is None:
            self.get_logger().warning("tf2_msgs is not installed: no /tf")
        self._warm_up()
        self.join()

    def _warm_up(self) -> None:
        """One throw-away step (JIT compilation of the mechanics kernels) before joining the
        exchange, so that the first tick takes as long as any other."""
        zeros = np.zeros(self.n)
        loads = CoreMagneticState(
            flux_linkage_Wb=zeros, incremental_inductance_H=zeros,
            dflux_dpose=np.zeros((self.n, 6)), force_N=np.zeros((self.n, 3)),
            moment_Nm=np.zeros((self.n, 3)), energy_J=zeros, coenergy_J=zeros, stats={})
        state = self.mechanics.step(WARM_UP_DT_S, self.state.copy(), loads, zeros)
        self.mechanics.face_pose(state)
        self.mechanics.contact_forces(state)

    def ready(self, tick: int) -> bool:
        return tick == 0 or (self.has("magnetic", tick - 1) and self.command.ready(tick))

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        force, stamp_ns = self.command.value(tick, self.safe)
        if tick > 0:
            loads = magnetic_from_msg(self.get("magnetic", tick - 1), self.n)
            self.state = self.mechanics.step(self.dt_ns * 1e-9, self.state, loads, force)
        msg, self._pose, _ = fill_pad_state(self.messages.at(tick), self.mechanics, tick,
                                            self.t_ns(tick), self.state, force, stamp_ns)
        return [(self.pub, msg)]

    def compute_after(self, tick: int) -> list[tuple[Any, Any]]:
        # /tf: nobody in the exchange waits for it, so it is built after the pad state is out.
        t_ns = self.t_ns(tick)
        if self.tf_pub is None or self.p["tf_rate_hz"] <= 0 or t_ns < self._next_tf_ns:
            return []
        self._next_tf_ns = t_ns + int(1e9 / self.p["tf_rate_hz"])
        return [(self.tf_pub, transforms(self._pose, t_ns, self._pad_x_m))]

    def _pad_x_m(self, k: int) -> float:
        return (k - (self.n - 1) / 2) * self.p["pad_spacing_m"]

    def _publish_markers(self) -> None:
        markers = []
        rail = Marker(ns="rail", id=0, type=Marker.CUBE, action=Marker.ADD)
        rail.header.frame_id = RAIL_FRAME
        rail.pose.position.y = -RAIL_HEAD_HEIGHT_M / 2
        rail.pose.orientation.w = 1.0
        rail.scale.x, rail.scale.y = RAIL_LENGTH_M, RAIL_HEAD_HEIGHT_M
        rail.scale.z = self.pad_params[0].face_width_m
        rail.color.r = rail.color.g = rail.color.b = 0.6
        rail.color.a = 1.0
        markers.append(rail)
        for k, pad in enumerate(self.pad_params):
            m = Marker(ns="pads", id=k, type=Marker.CUBE, action=Marker.ADD)
            m.header.frame_id = pad_frame(k)
            m.pose.position.y = PAD_HEIGHT_M / 2  # the frame is the face centre
            m.pose.orientation.w = 1.0
            m.scale.x, m.scale.y, m.scale.z = pad.face_length_m, PAD_HEIGHT_M, pad.face_width_m
            m.color.r, m.color.g, m.color.b, m.color.a = 0.8, 0.3, 0.1, 0.9
            markers.append(m)
        self.markers_pub.publish(MarkerArray(markers=markers))

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        level, message = self.command.status()
        return level, message, {**self.runtime.report(), **self.command.diagnostics()}


def main(args: list[str] | None = None) -> None:
    spin_node(PadDynamicsNode, args)


if __name__ == "__main__":
    main()
