"""``supply_circuit``: the DC supply, ammeter and pad windings (the core's SupplyCircuit).

Tick n: from the circuit state of tick n-1, the supply voltage command of tick n-1 and the
magnetic state of tick n-1 (incremental inductance, motional back-EMF (∂ψ/∂x)·ẋ, which the EM
solver forms from the pads' twist of tick n-1), one ``SupplyCircuit.step`` gives the currents
and winding temperatures of tick n.

Managed (lifecycle) node: *active* = armed, the supply follows the commands; every other state
(unconfigured, inactive, finalized, and after an error) = de-energised, the supply is held at
``safe_supply_voltage_v`` (the currents decay, the graph keeps ticking). Each transition out of
active (deactivate, cleanup, shutdown, error) says so in the log and on /diagnostics; a
finalized node stays de-energised for good (restart it to arm again). With ``autostart``
(default) it configures and arms itself at start; ``ros2 lifecycle set /supply_circuit
deactivate`` disarms. A fault of the clock (STATE_FAULT) disarms it too.

Commands: ``command_mode: lockstep`` waits for the test sequence's (or a lockstep
controller's) command stamped t_(n-1); ``latest`` uses the last valid command of an external
controller. Commands are validated (limits, finiteness, frame, stamps); in real-time mode a
watchdog switches the supply to ``safe_supply_voltage_v`` when valid commands stop arriving.
The limits, the safe value, the stamp tolerances and the watchdog take effect when set
(``ros2 param set``): a command in force that the new limits exclude is replaced by the safe
value. Frames and stamps follow commands.py's rules: ``header.frame_id`` empty or ``rail``
(any other is rejected as ``wrong_frame``), a zero stamp is "now, as received".
"""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from rclpy.lifecycle import State, TransitionCallbackReturn

from magbrake_msgs.msg import CircuitState, ClockStatus, MagneticState, SupplyCommand

from ..circuit import SupplyCircuit
from .commands import CommandGate, Watchdog
from .common import (
    DiagnosticsReporter,
    LifecycleParticipant,
    MessageRing,
    ParamSpec,
    Participant,
    SinceLast,
    declare,
    load_rig_config,
    nparray,
    spin_node,
    time_ns_of,
)
from .messages import fill_circuit_state
from .qos import qos_of
from .topics import CIRCUIT_STATE, CLOCK_STATUS, MAGNETIC_STATE, RAIL_FRAME, SUPPLY_COMMAND

__all__ = ["SupplyCircuitNode", "main", "COMMAND_PARAMS", "CommandInput"]

ERROR_LOG_THROTTLE_S = 2.0
WARM_UP_DT_S = 1e-3  # [s] step of the throw-away warm-up steps (JIT compilation)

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
    ParamSpec("safe_supply_voltage_v", 0.0, "supply voltage of the safe state (disarmed, "
              "watchdog, clock fault) and before the first valid command in latest mode [V]",
              -1e4, 1e4),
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
    """A validated command topic for a participant: lockstep (keyed by tick) or latest.

    ``limits`` gives the (lower, upper) command limits from the parameters and ``safe`` the
    safe command; both, the stamp tolerances and the watchdog timeout are applied again
    whenever a parameter is set. The command in force falls back to the safe one when the
    watchdog trips (real time, latest mode) or the clock faults."""

    def __init__(self, node: Participant | LifecycleParticipant, gate: CommandGate,
                 params: dict[str, Any], values_of: Any, key: str,
                 limits: Callable[[dict[str, Any]], tuple[float, float]],
                 safe: Callable[[], np.ndarray]) -> None:
        self.node, self.gate, self.p, self.values_of, self.key = node, gate, params, values_of, key
        self.limits, self.safe = limits, safe
        self.lockstep = params["command_mode"] == "lockstep"
        self.watchdog = Watchdog(params["watchdog_timeout_s"])
        self.realtime = False
        self.clock_fault = ""  # the clock's fault once it faulted
        self.held_stamp_ns = 0  # header stamp of the command in force, as received (0: none)
        self.on_clock_fault: Callable[[str], None] | None = None
        self._since = SinceLast()
        node.inbox[key] = {}
        node.create_subscription(ClockStatus, CLOCK_STATUS.name, self._on_clock_status,
                                 qos_of(CLOCK_STATUS))
        self.apply_params()
        node.add_post_set_parameters_callback(lambda _: self.apply_params())

    def apply_params(self) -> None:
        """Put the parameters in force; a held (or queued) command outside the new limits is
        replaced by the safe one."""
        gate, p = self.gate, self.p
        gate.lower, gate.upper = self.limits(p)
        gate.max_age_ns = int(p["command_max_age_s"] * 1e9)
        gate.future_tolerance_ns = int(p["command_future_tolerance_s"] * 1e9)
        self.watchdog.timeout_s = p["watchdog_timeout_s"]
        safe = np.asarray(self.safe(), dtype=float)
        if not self._within(gate.held):
            self.node.get_logger().warning(
                f"{gate.name} command in force {gate.held.tolist()[:6]} is outside the limits "
                f"[{gate.lower:g}, {gate.upper:g}] now: the safe value {safe.tolist()[:6]} "
                "instead")
            gate.held, self.held_stamp_ns = safe.copy(), 0
        box = self.node.inbox[self.key]
        for tick, (value, _) in box.items():
            if not self._within(value):
                box[tick] = (safe.copy(), 0)

    def _within(self, values: np.ndarray) -> bool:
        return values.size == 0 or (float(values.min()) >= self.gate.lower and
                                    float(values.max()) <= self.gate.upper)

    def _on_clock_status(self, msg: ClockStatus) -> None:
        self.realtime = msg.mode == ClockStatus.MODE_REALTIME
        if msg.state == ClockStatus.STATE_FAULT and not self.clock_fault:
            self.clock_fault = msg.fault or "clock fault"
            self.node.get_logger().error(f"the clock faulted ({self.clock_fault}): "
                                         f"{self.gate.name} in the safe state")
            if self.on_clock_fault is not None:
                self.on_clock_fault(self.clock_fault)

    def offer(self, msg: Any) -> None:
        node, gate = self.node, self.gate
        stamp_ns = time_ns_of(msg.header.stamp)
        values = np.asarray(self.values_of(msg), dtype=float).ravel()
        # Stamps are judged against the tick computed last and, for the future, the newest
        # tick the clock opened (what /clock announced): commands.py's stamp rule.
        reason = gate.offer(values, msg.header.frame_id, stamp_ns,
                            node.t_ns(max(node.done_tick, 0)),
                            node.t_ns(max(node.opened_tick, node.done_tick, 0)))
        if reason is None:
            self.held_stamp_ns = stamp_ns
            if self.watchdog.tripped:
                node.get_logger().info(f"valid {gate.name} command again: leaving the safe state")
            self.watchdog.feed(time.monotonic())
        else:
            node.get_logger().error(gate.describe(values, reason),
                                    throttle_duration_sec=ERROR_LOG_THROTTLE_S)
        if self.lockstep and node.dt_ns and stamp_ns % node.dt_ns == 0 and reason != "stale":
            # The command of tick k (valid, or refused: then the held one) releases tick k+1.
            node.keep(self.key, stamp_ns // node.dt_ns, (gate.held.copy(), self.held_stamp_ns))
        node.try_advance()

    def ready(self, tick: int) -> bool:
        return not self.lockstep or tick == 0 or (tick - 1) in self.node.inbox[self.key]

    def value(self, tick: int, safe: np.ndarray) -> tuple[np.ndarray, int]:
        """The command in force for tick ``tick`` and its stamp as received (``safe`` and 0
        when the watchdog tripped or the clock faulted)."""
        if self.clock_fault:
            return safe, 0
        if self.lockstep:
            return self.node.inbox[self.key][tick - 1] if tick > 0 else \
                (self.gate.held, self.held_stamp_ns)
        if self.realtime:
            self.watchdog.arm(time.monotonic())
            if self.watchdog.check(time.monotonic()):
                self.node.get_logger().error(
                    f"watchdog: no valid {self.gate.name} command for "
                    f"{self.watchdog.timeout_s:g} s: safe state {safe.tolist()}")
        return (safe, 0) if self.watchdog.tripped else (self.gate.held, self.held_stamp_ns)

    def status(self) -> tuple[int, str]:
        """Level and message of this input for the node's diagnostics: ERROR in the safe state
        (watchdog, clock fault), WARN for commands rejected since the previous report."""
        if self.clock_fault:
            return 2, f"clock fault: {self.gate.name} in the safe state"
        if self.watchdog.tripped:
            return 2, f"watchdog tripped: {self.gate.name} in the safe state"
        rejected = self._since("rejected", self.gate.rejected_total)
        if rejected:
            return 1, f"{rejected} {self.gate.name} commands rejected in the last period"
        return 0, f"{self.gate.name} commands valid"

    def diagnostics(self) -> dict[str, str]:
        out = {f"{self.gate.name}_rejected_{k}": str(v) for k, v in self.gate.rejected.items()}
        out[f"{self.gate.name}_rejected"] = str(self.gate.rejected_total)
        out[f"{self.gate.name}_accepted"] = str(self.gate.accepted)
        out[f"{self.gate.name}_limits"] = f"[{self.gate.lower:g}, {self.gate.upper:g}]"
        out["watchdog_tripped"] = str(self.watchdog.tripped)
        out["watchdog_trips"] = str(self.watchdog.trips)
        if self.clock_fault:
            out["clock_fault"] = self.clock_fault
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
        self.armed = False
        self.disarmed_because = "not configured yet"  # why the supply is de-energised
        self.finalized = False
        gate = CommandGate("supply_voltage", self.p["min_supply_voltage_v"],
                           self.p["max_supply_voltage_v"], held=self.safe.copy(), length=1,
                           frame=RAIL_FRAME)
        self.command = CommandInput(
            self, gate, self.p, lambda m: [m.supply_voltage_v], "command",
            limits=lambda p: (p["min_supply_voltage_v"], p["max_supply_voltage_v"]),
            safe=lambda: self.safe)
        self.command.on_clock_fault = self._on_clock_fault
        self.subscribe_decoded(SupplyCommand, SUPPLY_COMMAND, self.command.offer)
        self.add_input("magnetic", MagneticState, MAGNETIC_STATE)
        self.pub = self.create_publisher(CircuitState, CIRCUIT_STATE.name, qos_of(CIRCUIT_STATE))
        self.messages = MessageRing(CircuitState)
        self.diagnostics = DiagnosticsReporter(self, "magbrake supply circuit", self._diagnostics)
        # Warm up (JIT compilation of the circuit's kernels) before joining the exchange: the
        # clock would otherwise see a first tick that takes as long as the compilation.
        self.circuit.step(WARM_UP_DT_S, float(self.safe[0]), self.j.copy(),
                          self.temperature_C.copy(), np.ones(self.n), np.zeros(self.n))
        self.join()
        if self.p["autostart"]:
            self.trigger_configure()
            self.trigger_activate()

    @property
    def safe(self) -> np.ndarray:
        """The supply voltage command of the safe state [V] (as set now)."""
        return np.array([self.p["safe_supply_voltage_v"]])

    # -- lifecycle: arm / disarm ---------------------------------------------------------
    def _de_energise(self, why: str, error: bool = False) -> None:
        was_armed, self.armed = self.armed, False
        self.disarmed_because = why
        text = (f"{why}: supply de-energised, at {self.safe[0]:g} V" if was_armed else
                f"{why}: supply stays de-energised, at {self.safe[0]:g} V")
        # Two call sites: rclpy refuses a second severity from one (ValueError).
        if error:
            self.get_logger().error(text)
        else:
            self.get_logger().info(text)
        self.diagnostics.publish()

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        self.get_logger().info(f"configured (disarmed: supply at {self.safe[0]:g} V)")
        self.disarmed_because = "configured, not armed"
        return super().on_configure(state)

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        if self.command.clock_fault:
            self.get_logger().error(f"not arming: the clock faulted ({self.command.clock_fault})")
            return TransitionCallbackReturn.FAILURE
        self.armed = True
        self.get_logger().info("armed: the supply follows the commands")
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._de_energise("deactivated (disarmed)")
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        # Unconfigured forgets the command in force: arming again starts from the safe value.
        self.command.gate.held, self.command.held_stamp_ns = self.safe.copy(), 0
        self._de_energise("cleaned up (unconfigured; the command in force is forgotten)")
        return super().on_cleanup(state)

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self.finalized = True
        self._de_energise("shut down (finalized; restart the node to arm it again)")
        return super().on_shutdown(state)

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self._de_energise("transition error (disarmed)", error=True)
        return TransitionCallbackReturn.SUCCESS

    def _on_clock_fault(self, fault: str) -> None:
        if self._state_machine.current_state[1] == "active":
            self.trigger_deactivate()  # on_deactivate de-energises and says so
        self.disarmed_because = f"clock fault: {fault}"

    def ready(self, tick: int) -> bool:
        return tick == 0 or (self.has("magnetic", tick - 1) and self.command.ready(tick))

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        safe = self.safe
        command, stamp_ns = self.command.value(tick, safe) if self.armed else (safe, 0)
        voltage = float(command[0])
        if tick > 0:
            mag = self.get("magnetic", tick - 1)
            self.j, self.temperature_C = self.circuit.step(
                self.dt_ns * 1e-9, voltage, self.j, self.temperature_C,
                nparray(mag.incremental_inductance_h), nparray(mag.motional_emf_v))
        msg = fill_circuit_state(self.messages.at(tick), self.circuit, tick, self.t_ns(tick),
                                 voltage, self.j, self.temperature_C, stamp_ns)
        return [(self.pub, msg)]

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        level, message = self.command.status()
        values = {**self.runtime.report(), **self.command.diagnostics(),
                  "armed": str(self.armed), "lifecycle_state": self._state_machine.current_state[1],
                  "safe_supply_voltage_v": f"{self.safe[0]:g}"}
        if not self.armed:
            values["disarmed_because"] = self.disarmed_because
            if self.command.clock_fault or self.finalized:
                return 2, f"{self.disarmed_because}: supply de-energised", values
            return max(level, 1), f"{self.disarmed_because}: supply de-energised", values
        return level, message, values


def main(args: list[str] | None = None) -> None:
    spin_node(SupplyCircuitNode, args)


if __name__ == "__main__":
    main()
