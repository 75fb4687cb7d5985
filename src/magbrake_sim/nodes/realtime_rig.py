"""``realtime_rig``: the whole rig stepped in one node, for hardware in the loop at 1 kHz.

One thread of this node advances the core's coupled rig (:meth:`magbrake_sim.rig.Rig.step`,
the fixed-step partitioned scheme that the separate-node graph also runs, so both give the same
physics) on the wall-clock schedule of :mod:`.schedule`, and publishes each tick's results on
the graph's topics: /clock, circuit, magnetic and pad state, the emulated instruments' readings,
/tf. Only commands and readings cross DDS, so a tick costs the physics (microseconds compiled)
and a few publications instead of a chain of deliveries between processes. The executor (main
thread) takes the commands, services, parameters and lifecycle transitions, and publishes
status and diagnostics, so housekeeping never waits for the ticks nor the ticks for it.

Managed (lifecycle) node: *active* = armed, the supply and the actuators follow the commands;
any transition out of active (deactivate, cleanup, shutdown, error) and a fault disarm it:
supply at ``safe_supply_voltage_v``, actuators at zero force, said in the log and on
/diagnostics. The rig keeps ticking while disarmed (the currents decay), so a controller sees
the safe state in the readings. Command limits take effect on the next tick when set.

Commands (``magbrake_msgs/SupplyCommand``, ``ActuatorCommand``) follow the stamp and frame rules
of :mod:`.commands`; the stamp of the command in force is echoed in the circuit and pad state
(``command_stamp``). A controller that stamps its command with the stamp of the reading it
reacts to gets its loop's round trip measured (``command_round_trip`` on /diagnostics).
"""
from __future__ import annotations

import ctypes
import gc
import math
import os
import sys
import threading
import time
from typing import Any, Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy._rclpy_pybind11 import RCLError  # type: ignore[import-not-found]  # (compiled, no stubs)
from rclpy.clock import Clock
from rclpy.lifecycle import LifecycleNode, State, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock as ClockMsg

from magbrake_msgs.msg import (
    ActuatorCommand,
    CircuitState,
    ClockStatus,
    InstrumentReadings,
    MagneticState,
    PadState,
    SequenceStatus,
    SupplyCommand,
)

from ..rig import Rig, RigState
from .cdr import CdrReader, CdrWriter, blank
from .commands import CommandGate, Watchdog
from .common import (
    STEADY,
    ParamSpec,
    RuntimeStats,
    declare,
    load_rig_config,
    set_stamp,
    stamp_of,
    time_ns_of,
)
from .em_solver import to_msg as magnetic_msg
from .messages import TFMessage, fill_circuit_state, fill_pad_state, sequence_status, transforms
from .qos import qos_of
from .rig_sensors import PARAMS as INSTRUMENT_PARAMS
from .rig_sensors import acquisition_of
from .run_control import RunControl
from .schedule import OVERRUN_POLICIES, LatencyHistogram, TickSchedule
from .topics import (
    ACTUATOR_COMMAND,
    CIRCUIT_STATE,
    CLOCK,
    CLOCK_STATUS,
    DIAGNOSTICS,
    INSTRUMENT_READINGS,
    MAGNETIC_STATE,
    PAD_STATE,
    RAIL_FRAME,
    SEQUENCE_STATUS,
    SUPPLY_COMMAND,
    TF,
)

__all__ = ["RealtimeRigNode", "main", "PARAMS", "NODE_NAME", "PeriodicTask", "run_due"]

NODE_NAME = "realtime_rig"
STATUS_PERIOD_S = 0.5  # wall-clock period of the latched status
DIAGNOSTICS_PERIOD_S = 1.0  # wall-clock period of /diagnostics (the recent window of levels)
IDLE_WAIT_S = 0.05  # the tick loop's wait while not running
SPIN_MARGIN_S = 2e-4  # drive(): callbacks until this long before a tick, then a short sleep
LATE_SPIN_TICKS = 10  # drive(): behind schedule, an executor turn after this many late ticks
GC_PERIOD_S = 1.0  # drive(): a young-generation collection this often, in a tick's slack
GC_SLACK_S = 5e-4  # the slack before the next tick that such a collection needs
HOUSEKEEPING_SLACK_S = 5e-4  # drive(): the slack that status or diagnostics is published in
ERROR_LOG_THROTTLE_S = 2.0
PUBLISHED_RING = 4096  # ticks whose publication time is kept for the commands' round trip
_PR_SET_TIMERSLACK = 29  # prctl: wake-up slack of the calling thread [ns]
STATE_FAULT = getattr(ClockStatus, "STATE_FAULT", 4)
STATE_NAMES = {ClockStatus.STATE_IDLE: "idle", ClockStatus.STATE_RUNNING: "running",
               ClockStatus.STATE_PAUSED: "paused", ClockStatus.STATE_FINISHED: "finished",
               STATE_FAULT: "fault"}
OK, WARN, ERROR = 0, 1, 2

PARAMS = [
    ParamSpec("config_file", "", "rig configuration YAML ('' = default)", read_only=True),
    ParamSpec("model", "", "electromagnetic model; '' takes electromagnetic.model of the rig "
              "configuration", read_only=True),
    ParamSpec("dt_s", 1e-3, "tick length [s]", 1e-5, 1.0, read_only=True),
    ParamSpec("rate_factor", 1.0, "simulated seconds per wall-clock second [1]", 1e-3, 1e3),
    ParamSpec("end_time_s", -1.0, "simulation time at which the rig stops [s]; -1 never; 0 "
              "takes simulation.duration_s (else max_duration_s) of the rig configuration",
              -1.0, 1e9, read_only=True),
    ParamSpec("sequence", False, "run the rig's own test sequence in process (true) or follow "
              "an external controller's commands (false)", read_only=True),
    ParamSpec("stop_when_finished", True, "with sequence: finish when the test sequence is done"),
    ParamSpec("autostart", True, "configure, arm and start ticking at start-up (false: wait for "
              "the start or step service and the lifecycle transitions)", read_only=True),
    ParamSpec("start_after_subscribers", [""], "autostart: first wait until these nodes (by "
              "name) subscribe to the circuit, pad and magnetic state, e.g. a recorder that "
              "needs tick 0",
              read_only=True),
    ParamSpec("overrun_policy", "continue", "when behind schedule: continue (compute late ticks "
              "back to back, re-anchor beyond max_lag_ticks), slow_down (re-anchor at once: "
              "fresh readings, simulated time runs slow) or fault (continue, and fault the rig "
              "into its safe state when the recent overruns pass overrun_error_fraction)"),
    ParamSpec("overrun_error_fraction", 0.01, "fraction of overrun ticks in the last "
              "diagnostics period above which /diagnostics reports ERROR [1]", 0.0, 1.0),
    ParamSpec("min_rate_fraction", 0.99, "achieved / requested rate factor over the last "
              "diagnostics period below which /diagnostics reports ERROR [1]", 0.0, 1.0),
    ParamSpec("max_lag_ticks", 100, "continue: further behind than this, re-anchor the schedule",
              1, 100000, read_only=True),
    ParamSpec("realtime_priority", 0, "SCHED_FIFO priority of this process's threads (1-99; "
              "needs CAP_SYS_NICE or an rtprio limit, else a warning); 0 = normal scheduling",
              0, 99, read_only=True),
    ParamSpec("min_supply_voltage_v", -60.0, "lowest accepted supply voltage command [V]",
              -1e4, 1e4),
    ParamSpec("max_supply_voltage_v", 60.0, "highest accepted supply voltage command [V]",
              -1e4, 1e4),
    ParamSpec("safe_supply_voltage_v", 0.0, "supply voltage of the safe state [V]", -1e4, 1e4),
    ParamSpec("max_actuator_force_n", 5e4, "largest accepted actuator force command, either "
              "direction [N]", 0.0, 1e7),
    ParamSpec("command_max_age_s", 0.5, "commands stamped earlier than this before the rig's "
              "time are stale [s]", 0.0, 1e6),
    ParamSpec("command_future_tolerance_s", 0.001, "commands stamped later than the rig's /clock "
              "by more than this are refused [s]", 0.0, 1e6),
    ParamSpec("watchdog_timeout_s", 0.5, "after a first valid command: safe state when no valid "
              "command came for this wall time [s]; 0 disables", 0.0, 3600.0),
    ParamSpec("tf_rate_hz", 50.0, "rate of /tf in simulation time [Hz]; 0 disables", 0.0, 1e4),
    ParamSpec("magnetic_state_rate_hz", 100.0, "rate of /magbrake/em/state in simulation time "
              "[Hz] (no node of this layout needs it: for inspection and recording); 0 "
              "disables", 0.0, 1e6),
    ParamSpec("pad_spacing_m", 0.2, "display: distance between neighbouring pads in /tf [m]",
              0.0, 10.0),
    *INSTRUMENT_PARAMS,
]


def _validate(values: dict[str, Any]) -> str | None:
    if values["overrun_policy"] not in OVERRUN_POLICIES:
        return (f"overrun_policy must be one of {', '.join(OVERRUN_POLICIES)}, not "
                f"'{values['overrun_policy']}'")
    if values["min_supply_voltage_v"] > values["max_supply_voltage_v"]:
        return "min_supply_voltage_v must not exceed max_supply_voltage_v"
    if not values["min_supply_voltage_v"] <= values["safe_supply_voltage_v"] <= \
            values["max_supply_voltage_v"]:
        return "safe_supply_voltage_v must lie within the command limits"
    return None


def apply_realtime_priority(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` for every thread of this process (the DDS threads too: a
    command's delivery must not wait behind other work). Returns why it failed, or None."""
    if priority <= 0:
        return None
    failed = None
    for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except OSError as exc:  # no CAP_SYS_NICE / rtprio limit, or the thread ended
            if not os.path.exists(f"/proc/self/task/{tid}"):
                continue
            failed = f"{exc.strerror} (needs CAP_SYS_NICE or `ulimit -r {priority}`)"
    return failed


def _tight_wakeups() -> None:
    """The calling thread's timer slack to 1 µs (default 50 µs), for punctual ticks."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_TIMERSLACK, 1000, 0, 0, 0)
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


class PeriodicTask:
    """A callback due every ``period_s`` of wall time, run by drive() in a tick's slack."""

    def __init__(self, period_s: float, callback: Callable[[], None], start_s: float) -> None:
        self.period_s, self.callback = period_s, callback
        self.due_s = start_s + period_s

    def should_run(self, now_s: float, slack_s: float) -> bool:
        """Due and the slack holds it, or overdue by a period (a rig without slack)."""
        return now_s >= self.due_s and (slack_s > HOUSEKEEPING_SLACK_S
                                        or now_s >= self.due_s + self.period_s)

    def run(self, now_s: float) -> None:
        self.callback()
        # The next one period after this one was due, or a period from now when behind.
        self.due_s += self.period_s
        if self.due_s <= now_s:
            self.due_s = now_s + self.period_s


def run_due(tasks: list[PeriodicTask], now_s: float, slack_s: float) -> bool:
    """Run the first task that should run now (one per slack); whether one ran."""
    for task in tasks:
        if task.should_run(now_s, slack_s):
            task.run(now_s)
            return True
    return False


class _Command:
    """One command topic: its gate, the stamp of the command in force and its watchdog.
    ``limits()`` gives the (lower, upper) bounds in force now (parameters set at run time)."""

    def __init__(self, gate: CommandGate, watchdog_timeout_s: float,
                 limits: Callable[[], tuple[float, float]]) -> None:
        self.gate = gate
        self.limits = limits
        self.stamp_ns = 0  # of the command in force (0: none yet)
        self.watchdog = Watchdog(watchdog_timeout_s)
        self.window_rejected = 0

    def diagnostics(self) -> dict[str, str]:
        name = self.gate.name
        out = {f"{name}_rejected_{k}": str(v) for k, v in self.gate.rejected.items()}
        out.update({f"{name}_rejected": str(self.gate.rejected_total),
                    f"{name}_accepted": str(self.gate.accepted),
                    f"{name}_watchdog_tripped": str(self.watchdog.tripped),
                    f"{name}_watchdog_trips": str(self.watchdog.trips)})
        return out


class RealtimeRigNode(RunControl, LifecycleNode):
    """The coupled rig of the core, ticked on the wall clock (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare(self, PARAMS, _validate)
        cfg = load_rig_config(self.p["config_file"])
        if self.p["model"]:
            cfg = cfg.with_changes(**{"electromagnetic.model": self.p["model"]})
        self.rig = Rig(cfg)
        self.n = self.rig.pads
        self.dt_ns = int(round(self.p["dt_s"] * 1e9))
        end = self.p["end_time_s"]
        if end == 0.0:
            end = cfg.simulation.duration_s or cfg.simulation.max_duration_s
        self.end_tick = None if end < 0 else -(-int(round(end * 1e9)) // self.dt_ns)
        self.sequence_enabled = bool(self.p["sequence"])
        if not self.sequence_enabled:
            self.rig.sequence.phase = "done"  # commands come from outside
        self.state: RigState = self.rig.initial_state()
        self.state.magnetic = self.rig.magnetics(self.state)[3]  # tick 0's, published with it
        self.tick = 0  # the newest tick computed (0: the initial state)
        self.armed = False
        self.run_state = ClockStatus.STATE_IDLE
        self.fault_reason = ""
        self.step_target: int | None = None
        self._ended_wall: float | None = None  # when the run finished or faulted
        self._lock = threading.Lock()  # run-state changes between the executor and the ticks
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.schedule = TickSchedule(self.p["dt_s"], self.p["rate_factor"],
                                     self.p["overrun_policy"], self.p["max_lag_ticks"])
        self.runtime = RuntimeStats()  # compute and publication time per tick
        # 10 µs bins up to 0.1 s (beyond: the last bin, and the maximum): small enough that
        # reading its percentiles fits in a tick's slack.
        self.round_trip = LatencyHistogram(1e-5, 10_000)
        self.publish_failures = 0  # publications the middleware refused (logged, counted)
        self._published_wall = np.full(PUBLISHED_RING, np.nan)
        self._previous_supply_A = float(self.rig.circuit.supply_current(
            self.state.branch_current_A))
        self._next_tf_ns = 0  # next /tf and /magbrake/em/state due [ns of simulation time]
        self._next_magnetic_ns = 0
        self._window_start = (time.monotonic(), 0)
        self._sequence_reported: tuple[str, int] = ("", -1)
        # The commands applied during the newest tick (values and stamps), for its messages.
        self._voltage = float(self.p["safe_supply_voltage_v"])
        self._force = np.zeros(self.n)
        self._stamps = (0, 0)

        limit = self.p["max_actuator_force_n"]
        self.supply = _Command(CommandGate(
            "supply_voltage", self.p["min_supply_voltage_v"], self.p["max_supply_voltage_v"],
            held=np.array([self.p["safe_supply_voltage_v"]]), length=1, frame=RAIL_FRAME),
            self.p["watchdog_timeout_s"],
            lambda: (self.p["min_supply_voltage_v"], self.p["max_supply_voltage_v"]))
        self.actuator = _Command(CommandGate(
            "actuator_force", -limit, limit, held=np.zeros(self.n), length=self.n,
            frame=RAIL_FRAME), self.p["watchdog_timeout_s"],
            lambda: (-self.p["max_actuator_force_n"], self.p["max_actuator_force_n"]))
        self.acquisition = acquisition_of(self.p)

        self._clock_pub = self.create_publisher(ClockMsg, CLOCK.name, qos_of(CLOCK))
        self._circuit_pub = self.create_publisher(CircuitState, CIRCUIT_STATE.name,
                                                  qos_of(CIRCUIT_STATE))
        self._magnetic_pub = self.create_publisher(MagneticState, MAGNETIC_STATE.name,
                                                   qos_of(MAGNETIC_STATE))
        self._pads_pub = self.create_publisher(PadState, PAD_STATE.name, qos_of(PAD_STATE))
        self._readings_pub = self.create_publisher(InstrumentReadings, INSTRUMENT_READINGS.name,
                                                   qos_of(INSTRUMENT_READINGS))
        self._status_pub = self.create_publisher(ClockStatus, CLOCK_STATUS.name,
                                                 qos_of(CLOCK_STATUS))
        self._sequence_pub = self.create_publisher(SequenceStatus, SEQUENCE_STATUS.name,
                                                   qos_of(SEQUENCE_STATUS))
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                                      qos_of(DIAGNOSTICS))
        self._tf_pub = None if TFMessage is None else self.create_publisher(
            TFMessage, TF.name, qos_of(TF))
        # Per-tick messages: refilled namespaces written straight to CDR bytes (no rclpy
        # message to fill, no conversion of the arrays), the rest as messages.
        self._messages = {"clock": ClockMsg(), "circuit": blank(CircuitState),
                          "magnetic": MagneticState(), "pads": blank(PadState),
                          "readings": blank(InstrumentReadings)}
        # Which per-tick topics have subscribers (refreshed with the status, at start and twice
        # a second): what nobody listens to is neither built nor published.
        self._listened = dict.fromkeys(("clock", "circuit", "pads", "readings", "magnetic", "tf"),
                                       True)
        self._write = {name: CdrWriter(t) for name, t in (
            ("circuit", CircuitState), ("pads", PadState), ("readings", InstrumentReadings))}
        # (subscription, decoder, handler) of each command topic, which drive() also takes
        # from directly at the start of every tick.
        self._command_subs: list[tuple[Any, CdrReader, Callable[[Any], None]]] = []
        if not self.sequence_enabled:
            # Raw subscriptions decoded by CdrReader: a third of rclpy's cost per command.
            for msg_type, topic, callback in ((SupplyCommand, SUPPLY_COMMAND, self._on_supply),
                                              (ActuatorCommand, ACTUATOR_COMMAND,
                                               self._on_actuator)):
                read = CdrReader(msg_type)
                sub = self.create_subscription(msg_type, topic.name,
                                               lambda data, r=read, c=callback: c(r(data)),
                                               qos_of(topic), raw=True)
                self._command_subs.append((sub, read, callback))
        self.create_run_control_services()
        steady = Clock(clock_type=STEADY)
        self._housekeeping_timers = [
            self.create_timer(STATUS_PERIOD_S, self.publish_status, clock=steady),
            self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, clock=steady)]

        # Warm up (JIT compilation, first evaluations) before the schedule starts.
        self.rig.step(self.state.copy(), self.p["dt_s"], float(self.supply.gate.held[0]),
                      np.zeros(self.n) if not self.sequence_enabled else None)
        # The ticks run in drive() when main() spins this node, else in a thread of their own.
        self._inline = False
        self._thread = threading.Thread(target=self._run, name="realtime_rig_ticks", daemon=True)
        failed = apply_realtime_priority(self.p["realtime_priority"])
        if failed:
            self.get_logger().warning(f"realtime_priority {self.p['realtime_priority']}: "
                                      f"{failed}; running at normal priority")
        self.get_logger().info(
            f"{self.n} pads, model {self.rig.em.name}, dt = {self.p['dt_s']:g} s at rate "
            f"factor {self.p['rate_factor']:g}, "
            f"{'test sequence' if self.sequence_enabled else 'external commands'}, end "
            f"{'never' if self.end_tick is None else f'{self.end_tick * self.dt_ns * 1e-9:g} s'}"
            f", overrun policy {self.p['overrun_policy']}")
        if self.p["autostart"]:
            self.trigger_configure()
            self.trigger_activate()
            # Start from the executor's turns: the process's start-up work (gc.freeze's full
            # collection among it) must not fall into the first ticks.
            self._autostart_timer = self.create_timer(0.0, self._autostart, clock=steady)

    def _autostart(self) -> None:
        if self.run_state != ClockStatus.STATE_IDLE or self._autostart_timer.is_canceled():
            return  # an event of the timer queued before it was cancelled
        waited = {n for n in self.p["start_after_subscribers"] if n}
        if waited:  # subscribed to every per-tick state (a recorder needs tick 0 of each)
            topics = (CIRCUIT_STATE, PAD_STATE, MAGNETIC_STATE)
            if not all(waited <= {i.node_name for i in self.get_subscriptions_info_by_topic(
                    topic.name)} for topic in topics):
                self._autostart_timer.timer_period_ns = 50_000_000  # check again in 50 ms
                return
        self._autostart_timer.cancel()
        self.start()

    # -- lifecycle: arm / disarm ---------------------------------------------------------
    def _disarm(self, why: str) -> None:
        was = self.armed
        self.armed = False
        if was or why:
            self.get_logger().warning(
                f"{why}: disarmed, supply at {self.p['safe_supply_voltage_v']:g} V, actuators "
                "at 0 N")

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        if self.run_state == STATE_FAULT:
            self.get_logger().error(f"not arming: the rig is in fault ({self.fault_reason})")
            return TransitionCallbackReturn.FAILURE
        self.armed = True
        self.get_logger().info("armed: the supply and the actuators follow the commands")
        return super().on_activate(state)

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._disarm("deactivated")
        return super().on_deactivate(state)

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._disarm("cleaned up")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._disarm("shut down (finalized: stays safe)")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self._disarm("lifecycle error")
        return TransitionCallbackReturn.SUCCESS

    # -- commands ------------------------------------------------------------------------
    def _offer(self, command: _Command, values: Any, msg: Any) -> None:
        gate, p = command.gate, self.p
        gate.lower, gate.upper = command.limits()
        command.watchdog.timeout_s = p["watchdog_timeout_s"]
        gate.max_age_ns = int(p["command_max_age_s"] * 1e9)
        gate.future_tolerance_ns = int(p["command_future_tolerance_s"] * 1e9)
        now_ns = self.tick * self.dt_ns
        stamp_ns = time_ns_of(msg.header.stamp)
        values = np.asarray(values, dtype=float)
        reason = gate.offer(values, msg.header.frame_id, stamp_ns, now_ns)
        wall = time.monotonic()
        if reason is not None:
            command.window_rejected += 1
            self.get_logger().error(gate.describe(values, reason),
                                    throttle_duration_sec=ERROR_LOG_THROTTLE_S)
            return
        command.stamp_ns = stamp_ns or now_ns
        if command.watchdog.tripped:
            self.get_logger().info(f"valid {gate.name} command again: leaving the safe state")
        command.watchdog.feed(wall)
        if stamp_ns and stamp_ns % self.dt_ns == 0:
            tick = stamp_ns // self.dt_ns
            published = self._published_wall[tick % PUBLISHED_RING]
            if self.tick - PUBLISHED_RING < tick <= self.tick and not math.isnan(published):
                self.round_trip.add(wall - published)

    def _on_supply(self, msg: SupplyCommand) -> None:
        self._offer(self.supply, [msg.supply_voltage_v], msg)

    def _on_actuator(self, msg: ActuatorCommand) -> None:
        self._offer(self.actuator, msg.force_n, msg)

    def _command_in_force(self, command: _Command, safe: np.ndarray) -> tuple[np.ndarray, int]:
        """(values, stamp) applied during the next tick: safe when disarmed or when the
        watchdog tripped; within the limits in force now (a limit lowered while a command is
        held bounds it from the next tick on)."""
        watchdog = command.watchdog
        if watchdog.check(time.monotonic()):
            self.get_logger().error(f"watchdog: no valid {command.gate.name} command for "
                                    f"{watchdog.timeout_s:g} s: safe state")
        if not self.armed or watchdog.tripped:
            return safe, 0
        return np.clip(command.gate.held, *command.limits()), command.stamp_ns

    # -- the ticks -----------------------------------------------------------------------
    def _run(self) -> None:
        """The tick thread (when another executor hosts this node): ticks on schedule."""
        _tight_wakeups()
        while not self._stop.is_set():
            if self.run_state != ClockStatus.STATE_RUNNING:
                self._wake.wait(IDLE_WAIT_S)
                self._wake.clear()
                continue
            wait_s = self._tick_if_due()
            if wait_s > 0:
                self._stop.wait(wait_s) if wait_s > 2e-3 else time.sleep(wait_s)

    def drive(self, executor: Any, stop: Callable[[], bool]) -> None:
        """Tick on schedule and run ``executor``'s callbacks in this one thread, until
        ``stop()``: no second thread to share the interpreter with (what main() does).

        The executor runs in the slack between ticks only. Each tick first takes the commands
        that arrived straight from their subscriptions (a poll costs a fraction of an
        executor turn), so a command received just before a tick is in force during it, and
        a rig behind schedule computes its late ticks back to back with one executor turn
        every ``LATE_SPIN_TICKS`` for services and parameters."""
        self._inline = True
        _tight_wakeups()
        # Status and diagnostics go out in a tick's slack, not whenever their timers fall
        # due (a timer may fire just before a tick, and publishing takes a good part of a
        # period); when the rig has no such slack they still go out, one period late.
        for timer in self._housekeeping_timers:
            timer.cancel()
        start = time.monotonic()
        housekeeping = [PeriodicTask(STATUS_PERIOD_S, self.publish_status, start),
                        PeriodicTask(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics, start)]
        # The cyclic garbage collector runs between ticks, when there is time, instead of at
        # whatever allocation triggers it mid-tick (the per-tick objects are freed by reference
        # counting; cycles wait at most GC_PERIOD_S).
        gc.disable()
        last_gc = time.monotonic()
        late_ticks = 0
        while not stop():
            wait_s = self._tick_if_due() if self.run_state == ClockStatus.STATE_RUNNING \
                else IDLE_WAIT_S
            if wait_s <= 0:  # a tick was computed: the next may be due already
                late_ticks += 1
                if late_ticks % LATE_SPIN_TICKS == 0:
                    executor.spin_once(timeout_sec=0.0)
                    run_due(housekeeping, time.monotonic(), 0.0)
                continue
            late_ticks = 0
            if run_due(housekeeping, time.monotonic(), wait_s):
                continue
            if wait_s > GC_SLACK_S and time.monotonic() - last_gc > GC_PERIOD_S:
                gc.collect(1)
                last_gc = time.monotonic()
            elif wait_s > SPIN_MARGIN_S:
                executor.spin_once(timeout_sec=min(wait_s - SPIN_MARGIN_S, IDLE_WAIT_S))
            else:
                time.sleep(wait_s)

    def _take_commands(self) -> None:
        """Offer every command waiting in the command subscriptions (drive()'s thread only:
        the executor takes from them too, in the same thread)."""
        for sub, read, handle in self._command_subs:
            while True:
                taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                handle(read(taken[0]))

    def _tick_if_due(self) -> float:
        """Compute the next tick if it is due; returns the wait until it is due (0: computed)."""
        schedule, tick = self.schedule, self.tick + 1
        begin = time.monotonic()
        wait_s = schedule.due_s(tick) - begin
        if wait_s > 0:
            return wait_s
        schedule.before_tick(tick, begin)
        try:
            if self._inline:
                self._take_commands()
            self._advance(tick)
        except RCLError as exc:  # the middleware refused a publication: the tick is computed
            self.publish_failures += 1
            self.get_logger().error(f"tick {tick}: a publication failed ({exc}); "
                                    f"{self.publish_failures} so far",
                                    throttle_duration_sec=ERROR_LOG_THROTTLE_S)
        except Exception as exc:  # a model failure: fault, never a silent dead loop
            self.fault(f"tick {tick} failed: {type(exc).__name__}: {exc}")
            return 0.0
        now = time.monotonic()
        self.runtime.add(now - begin)
        schedule.published(tick, now)
        self._published_wall[tick % PUBLISHED_RING] = now
        self._after_tick(tick)
        return 0.0

    def _advance(self, tick: int) -> None:
        """Step the rig from tick-1 to tick with the commands in force, and publish."""
        p, rig, dt_s = self.p, self.rig, self.dt_ns * 1e-9
        if self.sequence_enabled:
            voltage = float(rig.circuit.profile(self.state.t_s)) if self.armed else \
                p["safe_supply_voltage_v"]
            force = None if self.armed else np.zeros(self.n)
            self._stamps = (0, 0)
        else:
            v, v_stamp = self._command_in_force(self.supply,
                                                np.array([p["safe_supply_voltage_v"]]))
            force, f_stamp = self._command_in_force(self.actuator, np.zeros(self.n))
            voltage = float(v[0])
            self._stamps = (v_stamp, f_stamp)
        if force is None:
            pose, rate = rig.mechanics.face_pose(self.state.mech)
            force = rig.sequence.actuator_force(self.state.t_s, pose[:, 1], rate[:, 1])
        self._voltage, self._force = voltage, np.asarray(force, dtype=float)
        state = rig.step(self.state, dt_s, voltage, self._force)
        self.state, self.tick = state, tick
        if self.sequence_enabled:
            supply = float(rig.circuit.supply_current(state.branch_current_A))
            rig.sequence.update(rig.observe(state, (supply - self._previous_supply_A) / dt_s))
            self._previous_supply_A = supply
        self._publish_tick(state)

    def _publish_tick(self, state: RigState) -> None:
        rig, tick = self.rig, self.tick
        t_ns = tick * self.dt_ns
        m = self._messages
        voltage, force, (v_stamp, f_stamp) = self._voltage, self._force, self._stamps
        listened = self._listened
        if listened["clock"]:
            clock = m["clock"]
            clock.clock = stamp_of(t_ns)
            self._clock_pub.publish(clock)
        circuit = fill_circuit_state(m["circuit"], rig.circuit, tick, t_ns, voltage,
                                     state.branch_current_A, state.temperature_C, v_stamp,
                                     np.asarray)
        # What a controller reacts to goes out first: the readings, then the circuit state.
        pose, rate = rig.mechanics.face_pose(state.mech)
        supply = circuit.ammeter_current_a
        sample = self.acquisition.update(t_ns, self.dt_ns * 1e-9, {
            "ammeter": np.array([supply]), "supply_voltage": np.array([circuit.supply_voltage_v]),
            "load_cell": force, "displacement": pose[:, 1]})
        if sample is not None and listened["readings"]:
            readings = m["readings"]
            readings.sequence = self.acquisition.sequence - 1
            readings.ammeter_current_a = float(sample["ammeter"][0])
            readings.supply_voltage_v = float(sample["supply_voltage"][0])
            readings.load_cell_force_n = sample["load_cell"]
            readings.displacement_m = sample["displacement"]
            set_stamp(readings.header, t_ns)
            readings.header.frame_id = RAIL_FRAME
            self._readings_pub.publish(self._write["readings"](readings))
        if listened["circuit"]:
            self._circuit_pub.publish(self._write["circuit"](circuit))
        if listened["pads"]:
            pads = fill_pad_state(m["pads"], rig.mechanics, tick, t_ns, state.mech, force,
                                  f_stamp, np.asarray)[0]
            self._pads_pub.publish(self._write["pads"](pads))
        magnetic = state.magnetic
        rate_hz = self.p["magnetic_state_rate_hz"]
        if magnetic is not None and rate_hz > 0 and t_ns >= self._next_magnetic_ns and \
                listened["magnetic"]:
            self._next_magnetic_ns = t_ns + int(1e9 / rate_hz)
            current = rig.circuit.pad_currents(state.branch_current_A)
            self._magnetic_pub.publish(magnetic_msg(
                magnetic, rig.em.name, tick, t_ns, current, rate, 0.0, m["magnetic"]))
        if self._tf_pub is not None and self.p["tf_rate_hz"] > 0 and t_ns >= self._next_tf_ns \
                and listened["tf"]:
            self._next_tf_ns = t_ns + int(1e9 / self.p["tf_rate_hz"])
            self._tf_pub.publish(transforms(pose, t_ns, self._pad_x_m))

    def _pad_x_m(self, k: int) -> float:
        return (k - (self.n - 1) / 2) * self.p["pad_spacing_m"]

    def _after_tick(self, tick: int) -> None:
        """Finish, pause at a step target, fault on overruns, report the sequence."""
        if self.sequence_enabled:
            key = (self.rig.sequence.phase, len(self.rig.sequence.detachments))
            if key != self._sequence_reported:
                self._sequence_reported = key
                self._sequence_pub.publish(
                    sequence_status(self.rig.sequence, tick, tick * self.dt_ns))
        finished = self.sequence_enabled and self.p["stop_when_finished"] and \
            self.rig.sequence.finished
        if (self.end_tick is not None and tick >= self.end_tick) or finished:
            self._disarm("finished")
            self._set_state(ClockStatus.STATE_FINISHED, f"finished at t = "
                            f"{tick * self.dt_ns * 1e-9:.6f} s (tick {tick}): "
                            f"{self.schedule.summary(tick, time.monotonic())}")
        elif self.step_target is not None and tick >= self.step_target:
            self.step_target = None
            self._set_state(ClockStatus.STATE_PAUSED, f"paused at tick {tick} (step done)")
        elif self.p["overrun_policy"] == "fault":
            window = self.schedule.window
            if window.ticks >= 100 and window.overrun_fraction > \
                    self.p["overrun_error_fraction"]:
                self.fault(f"{window.overruns} of the last {window.ticks} ticks overran "
                           f"(overrun_policy fault)")

    # -- run state -----------------------------------------------------------------------
    def _set_state(self, state: int, message: str) -> None:
        with self._lock:
            self.run_state = state
            ended = state in (ClockStatus.STATE_FINISHED, STATE_FAULT)
            self._ended_wall = time.monotonic() if ended else None
        # Two call sites: rclpy refuses a second severity from one (ValueError).
        if state == STATE_FAULT:
            self.get_logger().error(message)
        else:
            self.get_logger().info(message)
        self.publish_status()
        self._wake.set()

    def start(self) -> bool:
        """Publish tick 0 (the initial state) and start ticking."""
        if self.run_state != ClockStatus.STATE_IDLE:
            return False
        self._refresh_listened()
        self._publish_tick(self.state)
        if not self._inline:
            self._thread.start()
        self._resume("started")
        return True

    def _start_run(self) -> bool:
        return self.start()

    def _resume(self, what: str) -> None:
        self.schedule.start(self.tick + 1, time.monotonic())
        self._window_start = (time.monotonic(), self.tick)
        self._set_state(ClockStatus.STATE_RUNNING, f"{what} at tick {self.tick}")

    def fault(self, reason: str) -> None:
        """Safe state and stop ticking: the rig reports STATE_FAULT until restarted."""
        self.fault_reason = reason
        self._disarm("fault")
        self._set_state(STATE_FAULT, f"fault: {reason}")

    def close(self, why: str = "stopped") -> None:
        """Stop ticking and leave the supply de-energised (Ctrl-C, the launcher's end)."""
        self._disarm(why)
        self._stop.set()
        self._wake.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self.run_state == ClockStatus.STATE_RUNNING:
            with self._lock:
                self.run_state = ClockStatus.STATE_PAUSED
        self.get_logger().info(f"{why}: supply de-energised, {self.tick} ticks")

    # -- status and diagnostics ----------------------------------------------------------
    def _refresh_listened(self) -> None:
        pubs = {"clock": self._clock_pub, "circuit": self._circuit_pub, "pads": self._pads_pub,
                "readings": self._readings_pub, "magnetic": self._magnetic_pub,
                "tf": self._tf_pub}
        self._listened = {name: pub is not None and pub.get_subscription_count() > 0
                          for name, pub in pubs.items()}

    def publish_status(self) -> None:
        self._refresh_listened()
        schedule = self.schedule
        # The achieved rate is the run's: it stops counting when the run ends.
        now = self._ended_wall if self._ended_wall is not None else time.monotonic()
        p50, p99 = schedule.latency.percentiles_s(0.5, 0.99)
        msg = ClockStatus(
            mode=ClockStatus.MODE_REALTIME, state=self.run_state, tick=self.tick,
            dt_s=self.p["dt_s"],
            end_time_s=math.inf if self.end_tick is None else self.end_tick * self.dt_ns * 1e-9,
            rate_factor=self.p["rate_factor"],
            achieved_rate_factor=schedule.achieved_rate_factor(self.tick, now),
            overruns=schedule.overruns, participants=[NODE_NAME], latency_p50_s=p50,
            latency_p99_s=p99, waiting_for=[])
        msg.header.stamp = stamp_of(self.tick * self.dt_ns)
        self._status_pub.publish(msg)

    def diagnostics(self) -> tuple[int, str, dict[str, str]]:
        """Level, message and values over the last diagnostics period (counts since the start
        stay in the values)."""
        now, tick = time.monotonic(), self.tick
        start_wall, start_tick = self._window_start
        self._window_start = (now, tick)
        window = self.schedule.window.take()
        wall = now - start_wall
        rate = (tick - start_tick) * self.p["dt_s"] / wall if wall > 0 else 0.0
        p50, p99 = self.schedule.latency.percentiles_s(0.5, 0.99)
        rt50, rt99 = self.round_trip.percentiles_s(0.5, 0.99)
        rejected = self.supply.window_rejected + self.actuator.window_rejected
        self.supply.window_rejected = self.actuator.window_rejected = 0
        state = STATE_NAMES.get(self.run_state, str(self.run_state))
        values = {"state": state, "armed": str(self.armed), "tick": str(tick),
                  **self.runtime.report(),
                  "sim_time_s": f"{tick * self.dt_ns * 1e-9:.6f}",
                  "wall_time_s": f"{time.time():.6f}",
                  "dt_s": f"{self.p['dt_s']:g}", "rate_factor": f"{self.p['rate_factor']:g}",
                  "achieved_rate_factor": f"{rate:.4f}",
                  "overruns": str(self.schedule.overruns),
                  "publish_failures": str(self.publish_failures),
                  "recent_overruns": str(window.overruns), "recent_ticks": str(window.ticks),
                  "reanchors": str(self.schedule.reanchors),
                  "latency_p50_ms": f"{1e3 * p50:.3f}", "latency_p99_ms": f"{1e3 * p99:.3f}",
                  "recent_worst_latency_ms": f"{1e3 * window.worst_latency_s:.3f}",
                  "command_round_trip_p50_ms": f"{1e3 * rt50:.3f}",
                  "command_round_trip_p99_ms": f"{1e3 * rt99:.3f}",
                  "schedule_anchor_monotonic_s": f"{self.schedule.anchor_wall_s:.6f}",
                  "schedule_anchor_tick": str(self.schedule.anchor_tick),
                  **self.supply.diagnostics(), **self.actuator.diagnostics()}
        if self.fault_reason:
            values["fault"] = self.fault_reason
        running = self.run_state == ClockStatus.STATE_RUNNING and window.ticks > 0
        if self.run_state == STATE_FAULT:
            return ERROR, f"fault: {self.fault_reason}", values
        if self.supply.watchdog.tripped or self.actuator.watchdog.tripped:
            return ERROR, "watchdog tripped: supply and actuators in the safe state", values
        if running and window.overrun_fraction > self.p["overrun_error_fraction"]:
            return ERROR, (f"cannot keep real time: {window.overruns} of {window.ticks} ticks "
                           f"overran, rate factor {rate:.3f}"), values
        if running and rate < self.p["min_rate_fraction"] * self.p["rate_factor"]:
            return ERROR, f"cannot keep real time: rate factor {rate:.3f}", values
        if not self.armed:
            return WARN, f"{state}, disarmed: supply in the safe state", values
        if window.overruns or rejected:
            return WARN, f"{state}: {window.overruns} overruns, {rejected} commands rejected " \
                "in the last period", values
        return OK, f"{state}, armed", values

    def publish_diagnostics(self) -> None:
        level, message, values = self.diagnostics()
        status = DiagnosticStatus(level=bytes([level]), name=self.get_fully_qualified_name(),
                                  message=message, hardware_id="magbrake realtime rig",
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp_of(self.tick * self.dt_ns)
        self._diagnostics_pub.publish(msg)


def main(args: list[str] | None = None) -> None:
    """Run the node until Ctrl-C / SIGTERM, then leave the supply de-energised and exit 0."""
    import rclpy

    from .common import (
        SHUTDOWN,
        freeze_heap,
        init_without_signal_handlers,
        make_executor,
        single_thread_blas,
    )

    # Publications handed to Fast DDS's own thread: a slow reliable subscriber (a controller
    # that lags) must never block a tick (synchronous writes blocked ticks for tens of ms).
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
    with init_without_signal_handlers(args):
        single_thread_blas()
        sys.setswitchinterval(5e-4)  # a hosted tick thread waits at most this for the interpreter
        node = None if SHUTDOWN.requested else RealtimeRigNode()
        if node is not None:
            executor = make_executor()
            executor.add_node(node)
            freeze_heap()
            try:
                node.drive(executor, lambda: SHUTDOWN.requested or not rclpy.ok())
            finally:
                node.close("interrupted" if SHUTDOWN.requested else "stopped")
                executor.shutdown()
                node.destroy_node()
    SHUTDOWN.restore()


if __name__ == "__main__":
    main()
