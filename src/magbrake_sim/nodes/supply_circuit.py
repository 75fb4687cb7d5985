"""``supply_circuit``: the DC supply, ammeter and pad windings (the core's SupplyCircuit).

Tick n: from the circuit state of tick n-1, the supply voltage command of tick n-1 and the
magnetic state of tick n-1 (incremental inductance, motional back-EMF (∂ψ/∂x)·ẋ, which the EM
solver forms from the pads' twist of tick n-1), one ``SupplyCircuit.step`` gives the currents
and winding temperatures of tick n.

Managed (lifecycle) node: *active* = armed, the supply follows the commands; *inactive* =
disarmed, the supply is held at ``safe_supply_voltage_v`` (the currents decay, the graph keeps
ticking); an error in a transition leaves it disarmed. With ``autostart`` (default) it
configures and arms itself at start; ``ros2 lifecycle set /supply_circuit deactivate`` disarms.

Commands: ``command_mode: lockstep`` waits for the test sequence's (or a lockstep
controller's) command stamped t_(n-1); ``latest`` uses the last valid command of an external
controller. Commands are validated (limits, finiteness, stamps); in real-time mode a watchdog
switches the supply to ``safe_supply_voltage_v`` when valid commands stop arriving.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np
from rclpy.lifecycle import State, TransitionCallbackReturn

from magbrake_msgs.msg import CircuitState, ClockStatus, MagneticState, SupplyCommand

from ..circuit import SupplyCircuit
from .commands import CommandGate, Watchdog
from .common import (DiagnosticsReporter, LifecycleParticipant, MessageRing, ParamSpec,
                     Participant, declare, farray, load_rig_config, nparray, set_stamp, spin_node,
                     time_ns_of)
from .qos import qos_of
from .topics import CIRCUIT_STATE, CLOCK_STATUS, MAGNETIC_STATE, SUPPLY_COMMAND

__all__ = ["SupplyCircuitNode", "main", "COMMAND_PARAMS"]

KELVIN_OFFSET = 273.15  # the core works in °C, the messages in K
ERROR_LOG_THROTTLE_S = 2.0

COMMAND_PARAMS = [
    ParamSpec("command_mode", "lockstep", "lockstep: wait each tick for the command stamped "
              "t_(n-1) (test sequence, lockstep controller); latest: use the last valid command "
              "of an external controller", read_only=True),
    ParamSpec("command_max_age_s", 0.5, "commands stamped earlier than this before the node's "
              "time are stale [s]", 0.0, 1e6),
    ParamSpec("command_future_tolerance_s", 0.001, "commands stamped later than the node's time "
              "by more than this are refused [s]", 0.0, 1e6),
    ParamSpec("watchdog_timeout_s", 0.5, "real-time mode with command_mode latest: enter the "
              "safe state when no valid command came for this wall time [s]; 0 disables",
              0.0, 3600.0),
]

PARAMS = [
    ParamSpec("config_file", "", "rig configuration YAML ('' = default)", read_only=True),
    ParamSpec("min_supply_voltage_v", -60.0, "lowest accepted supply voltage command [V]",
              -1e4, 1e4),
    ParamSpec("max_supply_voltage_v", 60.0, "highest accepted supply voltage command [V]",
              -1e4, 1e4),
    ParamSpec("autostart", True, "configure and activate (arm) at start", read_only=True),
    ParamSpec("safe_supply_voltage_v", 0.0, "supply voltage of the safe state (watchdog) and "
              "before the first valid command in latest mode [V]", -1e4, 1e4),
    *COMMAND_PARAMS,
]


def validate_command_params(values: dict[str, Any]) -> str | None:
    if values["command_mode"] not in ("lockstep", "latest"):
        return f"command_mode must be 'lockstep' or 'latest', not '{values['command_mode']}'"
    return None


def _validate(values: dict[str, Any]) -> str | None:
    if values["min_supply_voltage_v"] > values["max_supply_voltage_v"]:
        return "min_supply_voltage_v must not exceed max_supply_voltage_v"
    if not values["min_supply_voltage_v"] <= values["safe_supply_voltage_v"] <= \
            values["max_supply_voltage_v"]:
        return "safe_supply_voltage_v must lie within the command limits"
    return validate_command_params(values)


class CommandInput:
    """A validated command topic for a participant: lockstep (keyed by tick) or latest."""

    def __init__(self, node: Participant, gate: CommandGate, params: dict[str, Any],
                 values_of: Any, key: str) -> None:
        self.node, self.gate, self.p, self.values_of, self.key = node, gate, params, values_of, key
        self.lockstep = params["command_mode"] == "lockstep"
        self.watchdog = Watchdog(params["watchdog_timeout_s"])
        self.realtime = False
        node.inbox[key] = {}
        node.create_subscription(ClockStatus, CLOCK_STATUS.name, self._on_clock_status,
                                 qos_of(CLOCK_STATUS))

    def _on_clock_status(self, msg: ClockStatus) -> None:
        self.realtime = msg.mode == ClockStatus.MODE_REALTIME

    def offer(self, msg: Any) -> None:
        node, gate = self.node, self.gate
        stamp_ns = time_ns_of(msg.header.stamp)
        now_ns = node.t_ns(max(node.done_tick, 0))
        values = np.asarray(self.values_of(msg), dtype=float).ravel()
        gate.max_age_ns = int(self.p["command_max_age_s"] * 1e9)
        gate.future_tolerance_ns = int(self.p["command_future_tolerance_s"] * 1e9)
        reason = gate.offer(values, msg.header.frame_id, stamp_ns, now_ns)
        if reason is None:
            if self.watchdog.tripped:
                node.get_logger().info(f"valid {gate.name} command again: leaving the safe state")
            self.watchdog.feed(time.monotonic())
        else:
            node.get_logger().error(gate.describe(values, reason),
                                    throttle_duration_sec=ERROR_LOG_THROTTLE_S)
        if self.lockstep and node.dt_ns and stamp_ns % node.dt_ns == 0 and reason != "stale":
            # The command of tick k (valid, or refused: then the held one) releases tick k+1.
            node.keep(self.key, stamp_ns // node.dt_ns, gate.held.copy())
        node.try_advance()

    def ready(self, tick: int) -> bool:
        return not self.lockstep or tick == 0 or (tick - 1) in self.node.inbox[self.key]

    def value(self, tick: int, safe: np.ndarray) -> np.ndarray:
        """The command in force for tick ``tick`` (safe value when the watchdog tripped)."""
        if self.lockstep:
            box = self.node.inbox[self.key]
            return box[tick - 1] if tick > 0 else self.gate.held
        if self.realtime:
            self.watchdog.arm(time.monotonic())
            if self.watchdog.check(time.monotonic()):
                self.node.get_logger().error(
                    f"watchdog: no valid {self.gate.name} command for "
                    f"{self.watchdog.timeout_s:g} s: safe state {safe.tolist()}")
        return safe if self.watchdog.tripped else self.gate.held

    def diagnostics(self) -> dict[str, str]:
        out = {f"{self.gate.name}_rejected_{k}": str(v) for k, v in self.gate.rejected.items()}
        out[f"{self.gate.name}_rejected"] = str(self.gate.rejected_total)
        out[f"{self.gate.name}_accepted"] = str(self.gate.accepted)
        out["watchdog_tripped"] = str(self.watchdog.tripped)
        out["watchdog_trips"] = str(self.watchdog.trips)
        return out


class SupplyCircuitNode(LifecycleParticipant):
    """Adapter over magbrake_sim.circuit.SupplyCircuit."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("supply_circuit", **kwargs)
        self.p = declare(self, PARAMS, _validate)
        cfg = load_rig_config(self.p["config_file"])
        self.circuit = SupplyCircuit(cfg)
        self.n = self.circuit.pads
        self.j = self.circuit.initial_branch_currents()
        self.temperature_C = self.circuit.params.initial_C.copy()
        safe = np.array([self.p["safe_supply_voltage_v"]])
        self.safe = safe
        gate = CommandGate("supply_voltage", self.p["min_supply_voltage_v"],
                           self.p["max_supply_voltage_v"], held=safe.copy(), length=1)
        self.command = CommandInput(self, gate, self.p, lambda m: [m.supply_voltage_v], "command")
        self.subscribe_decoded(SupplyCommand, SUPPLY_COMMAND, self.command.offer)
        self.add_input("magnetic", MagneticState, MAGNETIC_STATE)
        self.pub = self.create_publisher(CircuitState, CIRCUIT_STATE.name, qos_of(CIRCUIT_STATE))
        self.messages = MessageRing(CircuitState)
        self.diagnostics = DiagnosticsReporter(self, "magbrake supply circuit", self._diagnostics)
        self.armed = False
        self.join()
        if self.p["autostart"]:
            self.trigger_configure()
            self.trigger_activate()

    # -- lifecycle: arm / disarm ---------------------------------------------------------
    def on_activate(self, state: State) -> TransitionCallbackReturn:
        self.armed = True
        self.get_logger().info("armed: the supply follows the commands")
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self.armed = False
        self.get_logger().info(f"disarmed: supply at {self.safe[0]:g} V")
        return super().on_deactivate(state)

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self.armed = False
        self.get_logger().error(f"fault: disarmed, supply at {self.safe[0]:g} V")
        return TransitionCallbackReturn.SUCCESS

    def ready(self, tick: int) -> bool:
        return tick == 0 or (self.has("magnetic", tick - 1) and self.command.ready(tick))

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        voltage = float(self.command.value(tick, self.safe)[0]) if self.armed else \
            float(self.safe[0])
        if tick > 0:
            mag = self.get("magnetic", tick - 1)
            self.j, self.temperature_C = self.circuit.step(
                self.dt_ns * 1e-9, voltage, self.j, self.temperature_C,
                nparray(mag.incremental_inductance_h), nparray(mag.motional_emf_v))
        supply = self.circuit.supply_current(self.j)
        msg = self.messages.at(
            tick, tick=tick, supply_voltage_v=self.circuit.effective_supply_voltage(voltage, supply),
            ammeter_current_a=supply, pad_current_a=farray(self.circuit.pad_currents(self.j)),
            winding_temperature_k=farray(self.temperature_C + KELVIN_OFFSET),
            winding_resistance_ohm=farray(self.circuit.resistance_ohm(self.temperature_C)))
        set_stamp(msg.header, self.t_ns(tick))
        return [(self.pub, msg)]

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        values = {**self.runtime.report(), **self.command.diagnostics(),
                  "armed": str(self.armed)}
        if not self.armed:
            return 1, "disarmed: supply in the safe state", values
        if self.command.watchdog.tripped:
            return 2, "watchdog tripped: supply in the safe state", values
        rejected = self.command.gate.rejected_total
        return (1 if rejected else 0), f"{rejected} commands rejected", values


def main(args: list[str] | None = None) -> None:
    spin_node(SupplyCircuitNode, args)


if __name__ == "__main__":
    main()
