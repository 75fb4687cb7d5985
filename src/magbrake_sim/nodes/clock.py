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
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from rclpy.clock import Clock
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from magbrake_msgs.msg import ClockStatus, StepDone, Tick
from magbrake_msgs.srv import Step

from .common import (MAX_LOOKAHEAD_TICKS, STEADY, DiagnosticsReporter, ParamSpec, declare,
                     load_rig_config, spin_node, stamp_of)
from .qos import qos_of
from .topics import (CLOCK, CLOCK_STATUS, SRV_PAUSE, SRV_RESUME, SRV_START, SRV_STEP, STEP_DONE,
                     TICK)

__all__ = ["ClockNode", "main", "DEFAULT_PARTICIPANTS"]

DEFAULT_PARTICIPANTS = ["supply_circuit", "em_solver", "pad_dynamics", "rig_sensors",
                        "test_sequence"]
MAX_LAG_TICKS = 100  # real time: further behind than this, re-anchor instead of catching up
STATUS_PERIOD_S = 0.5  # wall-clock period of the latched status while running
HOUSEKEEPING_PERIOD_S = 0.05  # discovery wait and re-sends
# Tick 0 unacknowledged for this long after the start: not discovery any more but a fault (a
# participant that is not running, runs in another ROS_DOMAIN_ID or discovery range, or whose
# endpoints DDS failed to match): said as an error, and the re-sends go on.
START_FAULT_S = 10.0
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
    ParamSpec("resend_timeout_s", 0.5, "re-publish a tick not acknowledged within this wall "
              "time [s] (lost messages, late discovery)", 0.01, 60.0),
    ParamSpec("config_file", "", "rig configuration YAML ('' = default); used for end_time_s",
              read_only=True),
]


class ClockNode(Node):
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
        self.tick = -1  # newest open tick
        self.acked_tick = {name: -1 for name in self.participants}  # newest acknowledged
        self.finish_tick: int | None = None  # a participant reported finished at this tick
        self.step_target: int | None = None  # step service: run to this tick, then pause
        self.overruns = 0
        self.resends = 0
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
        self.create_service(Trigger, SRV_START[0], self._srv_start)
        self.create_service(Trigger, SRV_PAUSE[0], self._srv_pause)
        self.create_service(Trigger, SRV_RESUME[0], self._srv_resume)
        self.create_service(Step, SRV_STEP[0], self._srv_step)
        steady = Clock(clock_type=STEADY)
        self.create_timer(HOUSEKEEPING_PERIOD_S, self._housekeeping, clock=steady)
        # Real-time pacing only: in lockstep mode this timer is cancelled (_housekeeping), since
        # waking up every period for nothing costs CPU that the participants need.
        self._pace_timer = self.create_timer(self.period_s, self._pace, clock=steady)
        self._sync_pace_timer()
        self.diagnostics = DiagnosticsReporter(self, "magbrake clock", self._diagnostics)
        self._publish_status()
        self.get_logger().info(
            f"{self.p['mode']} clock, dt = {self.p['dt_s']:g} s, end = "
            f"{'never' if self.end_ns is None else f'{self.end_ns * 1e-9:g} s'}, participants: "
            f"{', '.join(self.participants)}")

    @staticmethod
    def _validate(values: dict[str, Any]) -> str | None:
        if values["mode"] not in ("lockstep", "realtime"):
            return f"mode must be 'lockstep' or 'realtime', not '{values['mode']}'"
        return None

    @property
    def realtime(self) -> bool:
        return self.p["mode"] == "realtime"

    @property
    def period_s(self) -> float:
        return self.p["dt_s"] / self.p["rate_factor"]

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

    def _on_done(self, msg: StepDone) -> None:
        if self.state in (ClockStatus.STATE_IDLE, ClockStatus.STATE_FINISHED) or \
                msg.node not in self.acked_tick or msg.tick <= self.acked_tick[msg.node] or \
                msg.tick > self.tick:
            return
        self.acked_tick[msg.node] = int(msg.tick)  # acknowledges every tick up to this one
        if msg.finished and (self.finish_tick is None or msg.tick < self.finish_tick):
            self.finish_tick = int(msg.tick)
        if self.completed > self._handled:
            self._handled = self.completed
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
            self._set_state(ClockStatus.STATE_FINISHED)
            wall = time.monotonic() - self._run_wall_start
            self.get_logger().info(
                f"finished at t = {final * self.dt_ns * 1e-9:.6f} s (tick {final}): "
                f"{(final - self._run_tick_start) / wall:.0f} ticks/s since (re)start, "
                f"{self.overruns} overruns")
            return
        if self.step_target is not None and done >= self.step_target:
            self.step_target = None
            self._set_state(ClockStatus.STATE_PAUSED)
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
            self._arm_pace(now)
            return
        if limit > self.tick:
            self._open(limit)

    def _arm_pace(self, now: float) -> None:
        """Real time: the pace timer fires when the next tick is due (a timer at the period,
        out of phase with the schedule, opened ticks half a period late on average); when
        that tick waits for acknowledgements instead, they open it, and the timer checks
        again a period later."""
        wait = self._due_wall(self.tick + 1) - now
        self._pace_timer.timer_period_ns = int((wait if wait > 0 else self.period_s) * 1e9)
        self._pace_timer.reset()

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
        if self.realtime and self.state == ClockStatus.STATE_RUNNING:
            self._open_allowed(self.finish_tick if self.p["stop_when_finished"] else None)

    def _sync_pace_timer(self) -> None:
        if self.realtime and self._pace_timer.is_canceled():
            self._pace_timer.reset()
        elif not self.realtime and not self._pace_timer.is_canceled():
            self._pace_timer.cancel()

    def _housekeeping(self) -> None:
        now = time.monotonic()
        self._sync_pace_timer()  # the mode parameter may have changed
        if self.state == ClockStatus.STATE_IDLE and self.p["autostart"]:
            if self._participants_subscribed():
                self._start()
        elif self.tick >= 0 and not self.complete and \
                now - self._opened_wall > self.p["resend_timeout_s"]:
            self.resends += 1
            waiting = self._waiting_for()
            text = (f"tick {self.tick} not acknowledged by {', '.join(waiting)} within "
                    f"{self.p['resend_timeout_s']:g} s: re-sending")
            if self.completed < 0 and now - self._run_wall_start > START_FAULT_S:
                self.get_logger().error(
                    f"{text}; nothing acknowledged {now - self._run_wall_start:.0f} s after the "
                    "start: are these nodes running, in this ROS_DOMAIN_ID and discovery range? "
                    "(ros2 node list)", throttle_duration_sec=10.0)
            elif self.completed < 0:  # endpoints still being discovered: expected at start
                self.get_logger().info(text, throttle_duration_sec=5.0)
            else:
                self.get_logger().warning(text, throttle_duration_sec=5.0)
            self._reopen()
        if now - self._last_status_wall >= STATUS_PERIOD_S:
            self._publish_status()

    def _reopen(self) -> None:
        self._open(self.tick)

    def _participants_subscribed(self) -> bool:
        """Every participant's node has a subscription to the tick topic matched by ours (by
        name: other subscribers, e.g. a benchmark's or Foxglove's, must not start the run
        before a participant is there)."""
        names = {info.node_name for info in self.get_subscriptions_info_by_topic(TICK.name)}
        return set(self.participants) <= names and \
            self._tick_pub.get_subscription_count() >= len(self.participants)

    def _waiting_for(self) -> list[str]:
        return sorted(n for n, t in self.acked_tick.items() if t < self.tick)

    # -- state machine -------------------------------------------------------------------
    def _set_state(self, state: int) -> None:
        self.state = state
        self._publish_status()

    def _start(self) -> bool:
        if self.state != ClockStatus.STATE_IDLE:
            return False
        self._anchor(0)
        self._set_state(ClockStatus.STATE_RUNNING)
        self._open(0)  # tick 0 alone: the initial state, while endpoints are still discovered
        return True

    def _srv_start(self, request: Trigger.Request, response: Trigger.Response):
        response.success = self._start()
        response.message = "started" if response.success else "already started"
        return response

    def _srv_pause(self, request: Trigger.Request, response: Trigger.Response):
        response.success = self.state == ClockStatus.STATE_RUNNING
        if response.success:
            self._set_state(ClockStatus.STATE_PAUSED)
        response.message = f"paused at tick {self.tick}" if response.success else "not running"
        return response

    def _resume(self) -> None:
        self._anchor(self.tick + 1)
        self._set_state(ClockStatus.STATE_RUNNING)
        if self.complete:
            self._complete()

    def _srv_resume(self, request: Trigger.Request, response: Trigger.Response):
        response.success = self.state == ClockStatus.STATE_PAUSED
        if response.success:
            self.step_target = None
            self._resume()
        response.message = "resumed" if response.success else "not paused"
        return response

    def _srv_step(self, request: Step.Request, response: Step.Response):
        if request.ticks < 1 or self.state not in (ClockStatus.STATE_IDLE,
                                                   ClockStatus.STATE_PAUSED):
            response.success = False
            response.message = "step needs ticks >= 1 and an idle or paused clock"
            return response
        self.step_target = self.tick + int(request.ticks)
        response.tick = self.step_target
        if self.state == ClockStatus.STATE_IDLE:
            self._start()
        else:
            self._resume()
        response.success, response.message = True, f"running {request.ticks} tick(s)"
        return response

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
            rate_factor=self.p["rate_factor"], achieved_rate_factor=self.achieved_rate_factor(),
            overruns=self.overruns, participants=self.participants,
            latency_p50_s=latency[0], latency_p99_s=latency[1],
            waiting_for=self._waiting_for() if self.tick >= 0 else [])
        msg.header.stamp = stamp_of(max(self.tick, 0) * self.dt_ns)
        self._status_pub.publish(msg)

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        states = {0: "idle", 1: "running", 2: "paused", 3: "finished"}
        values = {"mode": self.p["mode"], "state": states[self.state], "tick": str(self.tick),
                  "sim_time_s": f"{max(self.tick, 0) * self.dt_ns * 1e-9:.6f}",
                  "overruns": str(self.overruns), "resends": str(self.resends),
                  "achieved_rate_factor": f"{self.achieved_rate_factor():.4f}"}
        p50, p99 = self.latency_percentiles_s()
        if not math.isnan(p50):  # real time has completed ticks
            values.update({"latency_p50_ms": f"{1e3 * p50:.3f}",
                           "latency_p99_ms": f"{1e3 * p99:.3f}"})
        level = 1 if self.overruns or self.resends else 0  # WARN
        return level, f"{states[self.state]}, {self.overruns} overruns", values


def main(args: list[str] | None = None) -> None:
    spin_node(ClockNode, args)


if __name__ == "__main__":
    main()
