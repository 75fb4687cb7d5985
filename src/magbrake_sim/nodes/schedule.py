"""Real-time pacing of a fixed tick (no rclpy): when each tick is due on the wall clock, what
to do when the rig falls behind, and the statistics a controller writer needs (latency
percentiles, overruns in the recent window, achieved rate factor).

Tick n is due at ``anchor_wall + (n - anchor_tick) * period`` with ``period = dt / rate_factor``.
Its latency is the time from that instant to when its outputs were published; it overran when
they were published after tick n+1 was due. Policies when behind (``OVERRUN_POLICIES``):

- ``continue``: keep the schedule and compute late ticks back to back until on time again;
  more than ``max_lag_ticks`` behind, re-anchor (the rig then runs late, never stalls);
- ``slow_down``: never compute ticks back to back: a late tick re-anchors the schedule at once,
  so readings stay fresh and simulated time runs slower than wall time;
- ``fault``: as ``continue``, and the caller faults the rig into its safe state once the recent
  window's overruns pass the error fraction.

Times are ``time.monotonic()`` seconds (CLOCK_MONOTONIC: one clock for every process of the
machine, so another process can compare its receive times with the schedule).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["OVERRUN_POLICIES", "LatencyHistogram", "TickSchedule", "WindowCounts"]

OVERRUN_POLICIES = ("continue", "slow_down", "fault")


class LatencyHistogram:
    """Latencies in bins of ``bin_s`` up to ``bins * bin_s`` (the last bin: beyond)."""

    def __init__(self, bin_s: float, bins: int) -> None:
        self.bin_s = bin_s
        self.counts = np.zeros(bins, dtype=np.int64)
        self.max_s = 0.0

    def add(self, latency_s: float) -> None:
        latency_s = max(latency_s, 0.0)
        self.max_s = max(self.max_s, latency_s)
        self.counts[min(int(latency_s / self.bin_s), self.counts.size - 1)] += 1

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def percentiles_s(self, *quantiles: float) -> list[float]:
        """Upper bin edges of the quantiles [s]; NaN while empty."""
        cumulative = np.cumsum(self.counts)
        if cumulative[-1] == 0:
            return [math.nan] * len(quantiles)
        bins = np.searchsorted(cumulative, [q * cumulative[-1] for q in quantiles])
        return ((bins + 1) * self.bin_s).tolist()


@dataclass
class WindowCounts:
    """Ticks and overruns since the last :meth:`take` (the diagnostics period)."""

    ticks: int = 0
    overruns: int = 0
    worst_latency_s: float = 0.0

    def take(self) -> "WindowCounts":
        taken = WindowCounts(self.ticks, self.overruns, self.worst_latency_s)
        self.ticks, self.overruns, self.worst_latency_s = 0, 0, 0.0
        return taken

    @property
    def overrun_fraction(self) -> float:
        return self.overruns / self.ticks if self.ticks else 0.0


@dataclass
class TickSchedule:
    """The wall-clock schedule of a tick of ``dt_s`` at ``rate_factor``."""

    dt_s: float
    rate_factor: float = 1.0
    policy: str = "continue"
    max_lag_ticks: int = 100
    anchor_wall_s: float = 0.0
    anchor_tick: int = 0
    start_wall_s: float = 0.0
    start_tick: int = 0
    overruns: int = 0
    reanchors: int = 0
    window: WindowCounts = field(default_factory=WindowCounts)
    latency: LatencyHistogram = field(init=False)

    def __post_init__(self) -> None:
        if self.policy not in OVERRUN_POLICIES:
            raise ValueError(f"overrun policy must be one of {', '.join(OVERRUN_POLICIES)}, "
                             f"not '{self.policy}'")
        # Bins of a hundredth of the period, up to the re-anchoring lag and a margin.
        self.latency = LatencyHistogram(self.period_s / 100, 100 * (self.max_lag_ticks + 10))

    @property
    def period_s(self) -> float:
        return self.dt_s / self.rate_factor

    def start(self, next_tick: int, now_s: float) -> None:
        """Tick ``next_tick`` is due now (start, resume): the schedule and the achieved rate
        count from here."""
        self.anchor_wall_s, self.anchor_tick = now_s, next_tick
        self.start_wall_s, self.start_tick = now_s, next_tick

    def due_s(self, tick: int) -> float:
        return self.anchor_wall_s + (tick - self.anchor_tick) * self.period_s

    def before_tick(self, tick: int, now_s: float) -> None:
        """``tick`` is about to be computed at ``now_s``: re-anchor as the policy says."""
        lag_s = now_s - self.due_s(tick)
        if (self.policy == "slow_down" and lag_s > self.period_s) or \
                lag_s > self.max_lag_ticks * self.period_s:
            self.anchor_wall_s, self.anchor_tick = now_s, tick
            self.reanchors += 1

    def published(self, tick: int, now_s: float) -> float:
        """The outputs of ``tick`` are out at ``now_s``; returns its latency [s]."""
        latency_s = now_s - self.due_s(tick)
        self.latency.add(latency_s)
        self.window.ticks += 1
        self.window.worst_latency_s = max(self.window.worst_latency_s, latency_s)
        if latency_s > self.period_s:
            self.overruns += 1
            self.window.overruns += 1
        return latency_s

    def achieved_rate_factor(self, tick: int, now_s: float) -> float:
        """Simulated seconds per wall second from the start (or resume) to tick ``tick``."""
        wall = now_s - self.start_wall_s
        ticks = tick - self.start_tick + 1
        return ticks * self.dt_s / wall if wall > 0 and ticks > 0 else 0.0

    def summary(self, tick: int, now_s: float) -> str:
        """One line: achieved rate factor, overruns, latency percentiles."""
        p50, p99 = self.latency.percentiles_s(0.5, 0.99)
        ticks = tick - self.start_tick + 1
        return (f"rate factor {self.achieved_rate_factor(tick, now_s):.4f} of "
                f"{self.rate_factor:g}, {self.overruns} overruns in {ticks} ticks, latency "
                f"p50 {1e3 * p50:.3f} ms, p99 {1e3 * p99:.3f} ms, max "
                f"{1e3 * self.latency.max_s:.3f} ms")
