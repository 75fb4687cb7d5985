"""``clock``: owns simulation time, publishes /clock and opens the ticks of the lockstep exchange.

Lockstep mode keeps up to ``lookahead_ticks`` ticks open beyond the newest tick every participant
acknowledged (as fast as the graph allows; deterministic, since participants compute a tick
only from inputs keyed by tick, docs/nodes.md); ``lookahead_ticks: 1`` opens tick n+1 only once
tick n is acknowledged. Real-time mode opens tick n at its wall-clock time
``t0 + n dt / rate_factor``, never earlier, and within the same window: a graph that keeps up
computes each tick as it opens; one that falls behind computes the open ticks back to back
instead of waiting one wake-up chain per tick. A tick acknowledged after its successor was
due counts as an overrun (the schedule then catches up, or re-anchors when more than
``MAX_LAG_TICKS`` behind). Services: start, pause, resume, step.
This node runs on wall-clock time (it is the source of /clock).

Real time degrades, it does not stall: housekeeping (status, re-sends, diagnostics, the
participant timeout, the overrun policy) runs from every callback of the node when due, not
only from its own timer, which a busy pace timer can starve. Over the last second
(``OVERRUN_WINDOW_S``) the clock measures the fraction of completed ticks that overran and the
achieved rate factor; past ``overrun_error_fraction`` (or below ``min_rate_fraction`` of the
rate factor) /diagnostics says ERROR and ``overrun_policy`` applies: ``continue`` (keep going
late), ``slow_down`` (pace at the rate achieved, re-anchored; back up step by step once ticks
are on time again) or ``fault``.

Faults: when the open ticks make no progress for ``participant_timeout_s`` the clock faults the
run: state STATE_FAULT with the reason (naming the participants that stopped answering: a live
participant answers every re-sent tick with its newest acknowledgement, a dead one does not),
after which no tick opens; the supply circuit and the pad dynamics go to their safe state on it.
A participant whose acknowledgements go backwards was restarted: it cannot rejoin a running
rig (its integration state and the inputs of the ticks it missed are gone), so that faults the
run at once.
"""
from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np
from rclpy.clock import Clock
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg

from magbrake_msgs.msg import ClockStatus, StepDone, Tick

from .common import (
    MAX_LOOKAHEAD_TICKS,
    STEADY,
    DiagnosticsReporter,
    ParamSpec,
    declare,
    load_rig_config,
    spin_node,
    stamp_of,
)
from .qos import qos_of
from .run_control import RunControl
from .schedule import OVERRUN_POLICIES
from .topics import (
    CLOCK,
    CLOCK_STATUS,
    LOCKSTEP_OUTPUTS,
    STEP_DONE,
    TICK,
)

__all__ = ["ClockNode", "main", "DEFAULT_PARTICIPANTS"]

DEFAULT_PARTICIPANTS = ["supply_circuit", "em_solver", "pad_dynamics", "rig_sensors",
                        "test_sequence"]
MAX_LAG_TICKS = 100  # real time: further behind than this, re-anchor instead of catching up
STATUS_PERIOD_S = 0.5  # wall-clock period of the latched status while running
HOUSEKEEPING_PERIOD_S = 0.05  # discovery wait, re-sends, timeouts, overrun policy
# Tick 0 unacknowledged for this long after the start: not discovery any more but a fault (a
# participant that is not running, runs in another ROS_DOMAIN_ID or discovery range, or whose
# endpoints DDS failed to match): said as an error; the participant timeout is at least this
# before the first tick completed.
START_FAULT_S = 10.0
# A participant is "not answering" when it owes an acknowledgement and sent none since a
# re-sent tick that is at least this old (a live one answers each re-sent tick at once).
ANSWER_WAIT_S = 0.2
SILENT_RESENDS = 2  # the participant timeout is at least this many re-send periods and one
# The participant timeout counts the time the clock saw the ticks stalled: a gap between two
# housekeeping runs counts at most this much (the clock itself was blocked, e.g. by a
# participant's long computation in the same process, and saw nothing meanwhile).
OBSERVED_GAP_S = 0.5
OVERRUN_WINDOW_S = 1.0  # real time: overrun fraction and rate factor over this wall time
SLOW_DOWN_MARGIN = 0.9  # overrun_policy slow_down: pace at this fraction of the rate achieved
SPEED_UP_FACTOR = 1.25  # ... and, a window without overruns later, this much faster again
STATE_NAMES = {ClockStatus.STATE_IDLE: "idle", ClockStatus.STATE_RUNNING: "running",
               ClockStatus.STATE_PAUSED: "paused", ClockStatus.STATE_FINISHED: "finished",
               ClockStatus.STATE_FAULT: "fault"}
# Real time: a histogram of the ticks' latencies (from a tick's wall-clock time to its last
# acknowledgement) in bins of 1/LATENCY_BINS_PER_PERIOD of the period, up to the re-anchoring
# lag and a margin (the last bin: beyond).
LATENCY_BINS_PER_PERIOD = 100
LATENCY_BINS = LATENCY_BINS_PER_PERIOD * (MAX_LAG_TICKS + 10)

PARAMS = [
    ParamSpec("mode", "lockstep", "lockstep (advance when all participants acknowledged) or "
              "realtime (also pace ticks to wall-clock time / rate_factor)"),
    ParamSpec("dt_s", 1e-3, "tick length [s]", 1e-6, 1.0, read_only=True),
    ParamSpec("lookahead_ticks", 16, "ticks kept open beyond the newest tick every "
              "participant acknowledged (1 = strictly one tick at a time); in real-time mode a "
              "tick also never opens before its wall-clock time", 1, MAX_LOOKAHEAD_TICKS),
    ParamSpec("rate_factor", 1.0, "real-time mode: simulated seconds per wall-clock second [1]",
              1e-3, 1e3),
    ParamSpec("end_time_s", 0.0, "simulation time at which the clock stops [s]; 0 takes "
              "simulation.duration_s (else max_duration_s) of the rig configuration; -1 never",
              -1.0, 1e9),
    ParamSpec("stop_when_finished", True, "stop after a tick in which a participant (the test "
              "sequence) reported it is finished"),
    ParamSpec("participants", DEFAULT_PARTICIPANTS, "node names whose StepDone each tick waits "
              "for", read_only=True),
    ParamSpec("autostart", True, "start once every participant (by node name) subscribed to "
              "the tick topic"),
    ParamSpec("start_after_subscribers", [""], "autostart: also wait until these nodes (by "
              "name) subscribe to the tick topic and every per-tick output topic, without "
              "waiting for them each tick (a passive recorder, which needs tick 0)",
              read_only=True),
    ParamSpec("resend_timeout_s", 0.5, "re-publish a tick not acknowledged within this wall "
              "time [s] (lost messages, late discovery)", 0.01, 60.0),
    ParamSpec("config_file", "", "rig configuration YAML ('' = default); used for end_time_s",
              read_only=True),
    ParamSpec("participant_timeout_s", 5.0, "fault the run when the open ticks made no "
              "progress for this wall time [s] (at least START_FAULT_S before the first tick "
              "completed, and two re-send periods); 0 never", 0.0, 3600.0),
    ParamSpec("overrun_error_fraction", 0.05, "real time: /diagnostics at ERROR (and "
              "overrun_policy applies) when more than this fraction of the ticks completed in "
              "the last second overran [1]", 0.0, 1.0),
    ParamSpec("min_rate_fraction", 0.9, "real time: the same when the rate factor achieved "
              "over the last second is below this fraction of the one paced at [1]", 0.0, 1.0),
    ParamSpec("overrun_policy", "continue", "real time, past those thresholds: continue (keep "
              "going late), slow_down (pace at the rate achieved, re-anchored; faster again "
              "once on time) or fault (stop the run in its safe state, STATE_FAULT)"),
]


class ClockNode(RunControl, Node):
    """Simulation clock of the rig graph."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("clock", **kwargs)
        self.p = declare(self, PARAMS, self._validate)
        self.dt_ns = int(round(self.p["dt_s"] * 1e9))
        end = self.p["end_time_s"]
        if end == 0.0:
            sim = load_rig_config(self.p["config_file"]).simulation
            end = sim.duration_s or sim.max_duration_s
        self.end_ns = None if end < 0 else int(round(end * 1e9))
        # Last tick of the run: the first tick at or after end_time_s.
        self.end_tick = None if self.end_ns is None else -(-self.end_ns // self.dt_ns)
        self.participants = list(self.p["participants"])
        self.state = ClockStatus.STATE_IDLE
        self._start_pending = False  # start requested before every participant subscribed
        self.tick = -1  # newest open tick
        self.acked_tick = {name: -1 for name in self.participants}  # newest acknowledged
        self.finish_tick: int | None = None  # a participant reported finished at this tick
        self.step_target: int | None = None  # step service: run to this tick, then pause
        self.overruns = 0
        self.resends = 0
        self.fault = ""  # why the run faulted (STATE_FAULT)
        self.rate_factor = float(self.p["rate_factor"])  # paced at (slow_down lowers it)
        self.heard = {name: 0.0 for name in self.participants}  # wall time of the last StepDone
        self._progress_wall = 0.0  # wall time at which the completed tick last advanced
        self._stalled_s = 0.0  # wall time seen stalled since (OBSERVED_GAP_S)
        self._window: deque[tuple[float, int, int, int]] = deque()  # wall, counted, overruns, tick
        self._real_time_error = ""  # real time: the thresholds are exceeded (diagnostics)
        self._last_housekeeping = 0.0
        self._resent_wall = [0.0, 0.0]  # wall times of the two newest re-sends
        self._named: list[str] = []  # participants last said to be not answering
        self._reported = {"resends": 0, "overruns": 0}
        self._opened_wall = 0.0
        self._handled = -1  # newest completed tick acted upon
        self._counted = -1  # real time: newest completed tick checked for an overrun
        self._latency_counts = np.zeros(LATENCY_BINS, dtype=np.int64)  # real time, since start
        self._anchor_wall = 0.0  # real time: wall time at which tick _anchor_tick was due
        self._anchor_tick = 0
        self._run_wall_start = 0.0
        self._run_tick_start = 0
        self._last_status_wall = 0.0
        self._clock_pub = self.create_publisher(ClockMsg, CLOCK.name, qos_of(CLOCK))
        self._tick_pub = self.create_publisher(Tick, TICK.name, qos_of(TICK))
        self._status_pub = self.create_publisher(ClockStatus, CLOCK_STATUS.name,
                                                 qos_of(CLOCK_STATUS))
        self.create_subscription(StepDone, STEP_DONE.name, self._on_done, qos_of(STEP_DONE))
        self.create_run_control_services()
        steady = Clock(clock_type=STEADY)
        self.create_timer(HOUSEKEEPING_PERIOD_S, self._housekeeping, clock=steady)
        # Real-time pacing only: in lockstep mode this timer is cancelled (_housekeeping), since
        # waking up every period for nothing costs CPU that the participants need.
        self._pace_timer = self.create_timer(self.period_s, self._pace, clock=steady)
        self._sync_pace_timer()
        self.diagnostics = DiagnosticsReporter(self, "magbrake clock", self._diagnostics,
                                               sim_time_ns=lambda: max(self.tick, 0) * self.dt_ns)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._publish_status()
        self.get_logger().info(
            f"{self.p['mode']} clock, dt = {self.p['dt_s']:g} s, end = "
            f"{'never' if self.end_ns is None else f'{self.end_ns * 1e-9:g} s'}, participants: "
            f"{', '.join(self.participants)}")

    @staticmethod
    def _validate(values: dict[str, Any]) -> str | None:
        if values["mode"] not in ("lockstep", "realtime"):
            return f"mode must be 'lockstep' or 'realtime', not '{values['mode']}'"
        if values["overrun_policy"] not in OVERRUN_POLICIES:
            return (f"overrun_policy must be one of {', '.join(OVERRUN_POLICIES)}, not "
                    f"'{values['overrun_policy']}'")
        return None

    def _on_parameters_set(self, params: list[Parameter]) -> None:
        if any(p.name == "rate_factor" for p in params):
            self._set_rate_factor(float(self.p["rate_factor"]), "rate_factor set")

    def _set_rate_factor(self, rate_factor: float, why: str) -> None:
        """Pace at ``rate_factor`` from the next tick on (re-anchored)."""
        if rate_factor == self.rate_factor:
            return
        self.get_logger().info(f"{why}: pacing at rate factor {rate_factor:.4g} (was "
                               f"{self.rate_factor:.4g}) from tick {self.tick + 1}")
        self.rate_factor = rate_factor
        if self.state == ClockStatus.STATE_RUNNING and self._counted >= 0:
            self._anchor(self.tick + 1)
        self._window.clear()

    @property
    def realtime(self) -> bool:
        return self.p["mode"] == "realtime"

    @property
    def period_s(self) -> float:
        return self.p["dt_s"] / self.rate_factor

    # -- ticks ---------------------------------------------------------------------------
    @property
    def completed(self) -> int:
        """Newest tick that every participant acknowledged (-1: none)."""
        return min(self.acked_tick.values())

    @property
    def lookahead(self) -> int:
        return int(self.p["lookahead_ticks"])

    def _open(self, tick: int) -> None:
        """Open every tick up to ``tick`` (one Tick message; /clock follows it)."""
        self.tick = tick
        self._opened_wall = time.monotonic()
        t_ns = tick * self.dt_ns
        self._clock_pub.publish(ClockMsg(clock=stamp_of(t_ns)))
        msg = Tick(tick=tick, dt_s=self.p["dt_s"])
        msg.header.stamp = stamp_of(t_ns)
        self._tick_pub.publish(msg)

    def _due_wall(self, tick: int) -> float:
        return self._anchor_wall + (tick - self._anchor_tick) * self.period_s

    def _due_tick(self, now: float) -> int:
        """Real time: the newest tick whose wall-clock time has come (0.5 ms early allowed, as
        the pace timer wakes up with that much jitter)."""
        return self._anchor_tick + int((now - self._anchor_wall + 0.5e-3) // self.period_s)

    def _anchor(self, next_tick: int) -> None:
        self._anchor_wall, self._anchor_tick = time.monotonic(), next_tick
        self._run_wall_start, self._run_tick_start = self._anchor_wall, next_tick
        self._window.clear()
        self._phase_pace()

    def _phase_pace(self) -> None:
        """Real time: the pace timer fires at the period from the schedule's anchor, i.e.
        when each tick is due. It is re-phased only when the schedule is anchored (start,
        resume, a new rate factor), never per tick: rclpy's events executor stops serving a
        timer that callbacks reset at every tick (the graph in one process stalled after a
        few dozen ticks)."""
        if not self.realtime:
            return
        self._pace_timer.timer_period_ns = int(self.period_s * 1e9)
        self._pace_timer.reset()

    def _on_done(self, msg: StepDone) -> None:
        now = time.monotonic()
        self._housekeeping_if_due(now)
        if self.state in (ClockStatus.STATE_IDLE, ClockStatus.STATE_FINISHED,
                          ClockStatus.STATE_FAULT) or msg.node not in self.acked_tick:
            return
        if msg.tick < self.acked_tick[msg.node]:
            self._fault(f"{msg.node} restarted (acknowledged tick {msg.tick} after tick "
                        f"{self.acked_tick[msg.node]}): a node cannot rejoin a running rig, "
                        "its state and the inputs of the ticks it missed are gone; restart the "
                        "rig")
            return
        self.heard[msg.node] = now
        if msg.tick == self.acked_tick[msg.node] or msg.tick > self.tick:
            return
        self.acked_tick[msg.node] = int(msg.tick)  # acknowledges every tick up to this one
        if msg.finished and (self.finish_tick is None or msg.tick < self.finish_tick):
            self.finish_tick = int(msg.tick)
        if self.completed > self._handled:
            self._handled = self.completed
            self._progress_wall, self._stalled_s = now, 0.0
            self._complete()

    @property
    def complete(self) -> bool:
        """Every open tick is acknowledged."""
        return self.tick >= 0 and self.completed >= self.tick

    def _complete(self) -> None:
        """The participants acknowledged further ticks: finish, pause, or open more."""
        done = self.completed
        if self.realtime:
            if self._counted < 0:
                # Tick 0 (the initial state, exchanged while endpoints are still being
                # discovered) is done: the wall-clock schedule starts now, at tick 1.
                self._anchor(done + 1)
                self._counted = done
            self._count_overruns(done)
        stop = self.finish_tick if self.p["stop_when_finished"] else None
        if (self.end_tick is not None and done >= self.end_tick) or \
                (stop is not None and done >= stop):
            final = min(t for t in (self.end_tick, stop, done) if t is not None)
            self.tick = final  # participants may have computed up to lookahead - 1 ticks more
            wall = time.monotonic() - self._run_wall_start
            self._set_state(ClockStatus.STATE_FINISHED,
                            f"{(final - self._run_tick_start) / wall:.0f} ticks/s since "
                            f"(re)start, {self.overruns} overruns")
            return
        if self.step_target is not None and done >= self.step_target:
            self.step_target = None
            self._set_state(ClockStatus.STATE_PAUSED, "step done")
            return
        if self.state == ClockStatus.STATE_RUNNING:
            self._open_allowed(stop)

    def _open_allowed(self, stop: int | None) -> None:
        """Open every tick the window allows (and, in real time, whose time has come)."""
        limit = self.completed + self.lookahead
        for cap in (self.end_tick, self.step_target, stop):
            if cap is not None:
                limit = min(limit, cap)
        if self.realtime:
            if self.completed < 0:
                return  # tick 0 alone until it is done (see _complete)
            now = time.monotonic()
            if now - self._due_wall(self.completed + 1) > MAX_LAG_TICKS * self.period_s:
                # Too far behind to catch up: the schedule restarts at the next tick.
                self._anchor_wall, self._anchor_tick = now, self.tick + 1
            limit = min(limit, self._due_tick(now))
            if limit > self.tick:
                self._open(limit)
            return
        if limit > self.tick:
            self._open(limit)

    def _count_overruns(self, done: int) -> None:
        """Real time: every newly completed tick whose successor was already due overran; its
        latency is from its wall-clock time to now (the last acknowledgement covering it: an
        upper bound of when its outputs were out, as acknowledgements may cover several)."""
        now = time.monotonic()
        for tick in range(self._counted + 1, done + 1):
            due = self._due_wall(tick)
            if now > due + self.period_s:
                self.overruns += 1
            # (a tick may open up to 0.5 ms early: _due_tick)
            bin_index = int(max(now - due, 0.0) / self.period_s * LATENCY_BINS_PER_PERIOD)
            self._latency_counts[min(bin_index, LATENCY_BINS - 1)] += 1
        self._counted = max(self._counted, done)

    def _pace(self) -> None:
        self._housekeeping_if_due(time.monotonic())
        if self.realtime and self.state == ClockStatus.STATE_RUNNING:
            self._open_allowed(self.finish_tick if self.p["stop_when_finished"] else None)

    def _sync_pace_timer(self) -> None:
        if self.realtime and self._pace_timer.is_canceled():
            self._phase_pace()
        elif not self.realtime and not self._pace_timer.is_canceled():
            self._pace_timer.cancel()

    def _housekeeping_if_due(self, now: float) -> None:
        """Housekeeping from any callback (the pace timer, acknowledgements) when its own timer
        has not run for a period: the events executor can starve that timer."""
        if now - self._last_housekeeping >= HOUSEKEEPING_PERIOD_S:
            self._housekeeping()

    def _housekeeping(self) -> None:
        now = time.monotonic()
        gap = min(now - self._last_housekeeping, OBSERVED_GAP_S)
        self._last_housekeeping = now
        self._sync_pace_timer()  # the mode parameter may have changed
        if self.state == ClockStatus.STATE_IDLE and (self.p["autostart"] or self._start_pending):
            if self._participants_subscribed():
                self._start()
        elif self.state in (ClockStatus.STATE_RUNNING, ClockStatus.STATE_PAUSED) and \
                self.tick >= 0 and not self.complete:
            self._stalled_s += gap
            if not self._check_progress(now) and \
                    now - self._opened_wall > self.p["resend_timeout_s"]:
                self._resend(now)
        if self.realtime and self.state == ClockStatus.STATE_RUNNING:
            self._watch_real_time(now)
        if now - self._last_status_wall >= STATUS_PERIOD_S:
            self._publish_status()
        self.diagnostics.publish_if_late(now)

    def _resend(self, now: float) -> None:
        self.resends += 1
        # (before tick 0 completed, silence is discovery: see START_FAULT_S)
        silent = self._not_answering(now) if self.completed >= 0 else []
        waiting = self._waiting_for()
        if silent and silent != self._named:
            others = [n for n in waiting if n not in silent]
            self.get_logger().warning(
                f"tick {self.tick}: {', '.join(f'{n} not answering' for n in silent)} (no "
                f"acknowledgement for {now - min(self.heard[n] for n in silent):.1f} s, not even "
                "of the re-sent tick)" + (f"; {', '.join(others)} wait for its outputs"
                                          if others else ""))
        self._named = silent
        text = (f"tick {self.tick} not complete within {self.p['resend_timeout_s']:g} s "
                f"(owed by {', '.join(waiting)}): re-sending")
        if self.completed < 0 and now - self._run_wall_start > START_FAULT_S:
            self.get_logger().error(
                f"{text}; nothing acknowledged {now - self._run_wall_start:.0f} s after the "
                "start: are these nodes running, in this ROS_DOMAIN_ID and discovery range? "
                "(ros2 node list)", throttle_duration_sec=10.0)
        elif self.completed < 0:  # endpoints still being discovered: expected at start
            self.get_logger().info(text, throttle_duration_sec=5.0)
        elif not silent:  # every participant answers: a lost message, re-sent
            self.get_logger().warning(text, throttle_duration_sec=5.0)
        self._resent_wall = [self._resent_wall[1], now]
        self._reopen()

    def _not_answering(self, now: float) -> list[str]:
        """Participants that owe an acknowledgement and sent none since a re-sent tick (the
        newest one at least ANSWER_WAIT_S old): a live participant answers each at once."""
        previous, newest = self._resent_wall
        reference = newest if now - newest >= ANSWER_WAIT_S else previous
        return [n for n in self._waiting_for() if self.heard[n] < reference]

    def _check_progress(self, now: float) -> bool:
        """Fault the run when the open ticks made no progress for participant_timeout_s;
        True if it did."""
        timeout = self.p["participant_timeout_s"]
        if timeout <= 0:
            return False
        timeout = max(timeout, (SILENT_RESENDS + 1) * self.p["resend_timeout_s"])
        if self.completed < 0:
            timeout = max(timeout, START_FAULT_S)
        stalled_s = self._stalled_s
        if stalled_s <= timeout:
            return False
        silent = self._not_answering(now)
        if silent:
            reason = ", ".join(f"{n} not answering (last heard {now - self.heard[n]:.1f} s ago)"
                               for n in silent)
        else:
            reason = (f"{', '.join(self._waiting_for())} answer but do not complete the tick "
                      "(lost messages or a blocked input)")
        self._fault(f"no tick completed for {stalled_s:.1f} s (participant_timeout_s "
                    f"{self.p['participant_timeout_s']:g}) at tick {self.tick}: {reason}")
        return True

    # -- real time: overruns and rate over the last second --------------------------------
    def _recent(self, now: float) -> tuple[float, float, float] | None:
        """(overrun fraction, achieved rate factor, wall span) over the last OVERRUN_WINDOW_S
        (None before a sample of at least half the window)."""
        window = self._window
        window.append((now, self._counted, self.overruns, self.tick))
        while len(window) > 2 and now - window[1][0] >= OVERRUN_WINDOW_S:
            window.popleft()
        wall0, counted0, overruns0, tick0 = window[0]
        span = now - wall0
        if span < 0.5 * OVERRUN_WINDOW_S:
            return None
        counted = self._counted - counted0
        fraction = (self.overruns - overruns0) / counted if counted > 0 else 1.0
        return fraction, (self.tick - tick0) * self.p["dt_s"] / span, span

    def _watch_real_time(self, now: float) -> None:
        """Diagnostics level and overrun_policy from the last second of real time."""
        recent = self._recent(now)
        if recent is None or self._counted < 0:
            return
        fraction, rate, _ = recent
        self._recent_figures = (fraction, rate)
        limit, floor = self.p["overrun_error_fraction"], self.p["min_rate_fraction"]
        problems = []
        if fraction > limit:
            problems.append(f"{fraction:.0%} of the ticks of the last second overran "
                            f"(overrun_error_fraction {limit:g})")
        if rate < floor * self.rate_factor:
            problems.append(f"rate factor {rate:.3g} achieved, paced at {self.rate_factor:.4g} "
                            f"(min_rate_fraction {floor:g})")
        self._real_time_error = "; ".join(problems)
        policy = self.p["overrun_policy"]
        if problems:
            self.get_logger().error(f"real time not held: {self._real_time_error}",
                                    throttle_duration_sec=5.0)
            if policy == "fault":
                self._fault(f"real time not held: {self._real_time_error} (overrun_policy "
                            "fault)")
            elif policy == "slow_down":
                self._set_rate_factor(max(1e-3, SLOW_DOWN_MARGIN * rate), "overrun_policy "
                                      "slow_down")
        elif policy == "slow_down" and fraction == 0.0 and \
                self.rate_factor < self.p["rate_factor"]:
            self._set_rate_factor(min(self.p["rate_factor"], SPEED_UP_FACTOR * self.rate_factor),
                                  "on time again")

    def _reopen(self) -> None:
        self._open(self.tick)

    def _participants_subscribed(self) -> bool:
        """Every participant's node has a subscription to the tick topic matched by ours (by
        name: other subscribers, e.g. a benchmark's or Foxglove's, must not start the run
        before a participant is there)."""
        names = {info.node_name for info in self.get_subscriptions_info_by_topic(TICK.name)}
        if not (set(self.participants) <= names and
                self._tick_pub.get_subscription_count() >= len(self.participants)):
            return False
        observers = {n for n in self.p["start_after_subscribers"] if n}
        return all(observers <= {info.node_name for info in
                                 self.get_subscriptions_info_by_topic(topic.name)}
                   for topic in (TICK, *LOCKSTEP_OUTPUTS))

    def _waiting_for(self) -> list[str]:
        return sorted(n for n, t in self.acked_tick.items() if t < self.tick)

    # -- state machine -------------------------------------------------------------------
    def _set_state(self, state: int, why: str = "") -> None:
        """Change state, say so in the log (error for a fault) and publish the status."""
        before, self.state = self.state, state
        text = (f"{STATE_NAMES[before]} -> {STATE_NAMES[state]} at tick {self.tick} (t = "
                f"{max(self.tick, 0) * self.dt_ns * 1e-9:.6f} s)" + (f": {why}" if why else ""))
        if state == ClockStatus.STATE_FAULT:
            self.get_logger().error(text)
        else:
            self.get_logger().info(text)
        self._publish_status()

    def _fault(self, reason: str) -> None:
        """Stop the run: no tick opens any more; the status says STATE_FAULT and why."""
        if self.state in (ClockStatus.STATE_FINISHED, ClockStatus.STATE_FAULT):
            return
        self.fault = reason
        self.step_target = None
        if not self._pace_timer.is_canceled():
            self._pace_timer.cancel()
        self._set_state(ClockStatus.STATE_FAULT, reason)
        self.diagnostics.publish()

    @property
    def run_state(self) -> int:  # RunControl's name for the run state
        return self.state

    @run_state.setter
    def run_state(self, value: int) -> None:
        self.state = value

    def _start_run(self) -> bool:
        if self.state != ClockStatus.STATE_IDLE:
            return False
        if not self._participants_subscribed():
            # A participant subscribes to the ticks once it is ready (after its warm-up): tick 0
            # opened before would count it as not answering. The start waits for it, as
            # autostart does (housekeeping starts the run).
            self._start_pending = True
            self.get_logger().info("start requested: waiting for every participant to subscribe")
            return True
        return self._start()

    def _start(self) -> bool:
        if self.state != ClockStatus.STATE_IDLE:
            return False
        self._start_pending = False
        self._anchor(0)
        now = time.monotonic()
        self._progress_wall, self._stalled_s = now, 0.0
        self.heard = {name: now for name in self.participants}
        self._set_state(ClockStatus.STATE_RUNNING, "started")
        self._open(0)  # tick 0 alone: the initial state, while endpoints are still discovered
        return True

    def _resume(self, why: str) -> None:
        self._anchor(self.tick + 1)
        self._progress_wall, self._stalled_s = time.monotonic(), 0.0
        self._set_state(ClockStatus.STATE_RUNNING, why)
        if self.complete:
            self._complete()

    # -- status --------------------------------------------------------------------------
    def latency_percentiles_s(self) -> tuple[float, float]:
        """Real time: median and 99th percentile of the ticks' latency since the start [s]
        (to the upper edge of a bin, a hundredth of the period; NaN before the first completed
        tick)."""
        cumulative = np.cumsum(self._latency_counts)
        if cumulative[-1] == 0:
            return float("nan"), float("nan")
        bins = np.searchsorted(cumulative, [0.5 * cumulative[-1], 0.99 * cumulative[-1]])
        p50, p99 = ((bins + 1) * (self.period_s / LATENCY_BINS_PER_PERIOD)).tolist()
        return p50, p99

    def achieved_rate_factor(self) -> float:
        wall = time.monotonic() - self._run_wall_start
        ticks = self.tick - self._run_tick_start
        return ticks * self.p["dt_s"] / wall if wall > 0 and ticks > 0 else 0.0

    def _publish_status(self) -> None:
        self._last_status_wall = time.monotonic()
        latency = self.latency_percentiles_s()
        msg = ClockStatus(
            mode=ClockStatus.MODE_REALTIME if self.realtime else ClockStatus.MODE_LOCKSTEP,
            state=self.state, tick=max(self.tick, 0), dt_s=self.p["dt_s"],
            end_time_s=float("inf") if self.end_ns is None else self.end_ns * 1e-9,
            rate_factor=self.rate_factor, achieved_rate_factor=self.achieved_rate_factor(),
            overruns=self.overruns, participants=self.participants,
            latency_p50_s=latency[0], latency_p99_s=latency[1],
            waiting_for=self._waiting_for() if self.tick >= 0 else [], fault=self.fault)
        msg.header.stamp = stamp_of(max(self.tick, 0) * self.dt_ns)
        self._status_pub.publish(msg)

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        """Level from the recent past: ERROR on a fault or real time not held over the last
        second, WARN for re-sends, overruns or participants not answering since the previous
        report; the values keep the totals."""
        now = time.monotonic()
        state = STATE_NAMES[self.state]
        silent = self._not_answering(now) if self.state in (
            ClockStatus.STATE_RUNNING, ClockStatus.STATE_PAUSED) and self.tick >= 0 else []
        values = {"mode": self.p["mode"], "state": state, "tick": str(self.tick),
                  "sim_time_s": f"{max(self.tick, 0) * self.dt_ns * 1e-9:.6f}",
                  "overruns": str(self.overruns), "resends": str(self.resends),
                  "achieved_rate_factor": f"{self.achieved_rate_factor():.4f}",
                  "rate_factor": f"{self.p['rate_factor']:g}",
                  "paced_rate_factor": f"{self.rate_factor:.4g}",
                  "waiting_for": ", ".join(self._waiting_for()) if self.tick >= 0 else "",
                  "not_answering": ", ".join(silent), "fault": self.fault}
        if self.realtime and hasattr(self, "_recent_figures"):
            fraction, rate = self._recent_figures
            values.update({"recent_overrun_fraction": f"{fraction:.4f}",
                           "recent_rate_factor": f"{rate:.4f}"})
        p50, p99 = self.latency_percentiles_s()
        if not math.isnan(p50):  # real time has completed ticks
            values.update({"latency_p50_ms": f"{1e3 * p50:.3f}",
                           "latency_p99_ms": f"{1e3 * p99:.3f}"})
        resends = self._since("resends", self.resends)
        overruns = self._since("overruns", self.overruns)
        if self.state == ClockStatus.STATE_FAULT:
            return 2, f"fault: {self.fault}", values
        if self.realtime and self.state == ClockStatus.STATE_RUNNING and self._real_time_error:
            return 2, f"real time not held: {self._real_time_error}", values
        if silent:
            return 1, f"not answering: {', '.join(silent)}", values
        if resends or overruns:
            return 1, f"{state}, {overruns} overruns and {resends} re-sends in the last " \
                "period", values
        return 0, f"{state}, {self.overruns} overruns", values

    def _since(self, key: str, total: int) -> int:
        new = total - self._reported[key]
        self._reported[key] = total
        return new


def main(args: list[str] | None = None) -> None:
    spin_node(ClockNode, args)


if __name__ == "__main__":
    main()
