"""Validation of external commands (no rclpy): a command is accepted only when every value is
finite and within the configured limits, its frame and length are right and its stamp is
neither stale nor in the future; otherwise it is rejected, counted by reason, and the last
valid command stays in force. A watchdog says when valid commands stopped arriving.

The stamp rule (what a controller writer needs to know):

- a zero stamp means "now, as received" (``ros2 topic pub`` without a stamp is applied);
- otherwise the stamp is simulation time: stale when older than ``max_age_ns`` before the
  rig's current tick, future when later than the newest time the rig has announced on /clock
  (``horizon_ns``, which may run ahead of the tick being computed) by more than
  ``future_tolerance_ns``. Stamping a command with the stamp of the reading it reacts to, or
  with the controller's own /clock time, is always accepted while the graph keeps up or lags.

The frame rule: ``frame_id`` empty or the command's frame (``rail``); anything else is refused.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CommandGate", "Watchdog", "REASONS"]

REASONS = ("non_finite", "out_of_range", "wrong_frame", "wrong_length", "stale", "future")


@dataclass
class CommandGate:
    """Limits of one command topic; ``held`` is the command in force."""

    name: str
    lower: float
    upper: float
    held: np.ndarray
    length: int | None = None  # required number of values (None: any)
    frame: str | None = None  # required header.frame_id ("" is taken as it; None: any)
    max_age_ns: int = 500_000_000  # older than this against the node's time: stale
    future_tolerance_ns: int = 1_000_000  # stamped ahead of the node's time by more: future
    rejected: Counter = field(default_factory=Counter)
    accepted: int = 0

    def check(self, values: np.ndarray, frame_id: str, stamp_ns: int, now_ns: int,
              horizon_ns: int | None = None) -> str | None:
        """Why the command is refused, or None when it is valid. ``now_ns``: the rig's current
        simulation time; ``horizon_ns``: the newest time announced on /clock (default now)."""
        if self.length is not None and values.size != self.length:
            return "wrong_length"
        if values.size:
            # Two reductions instead of four array passes (this runs on every tick): min and
            # max propagate NaN, so both are finite exactly when every value is.
            lo, hi = float(values.min()), float(values.max())
            if not (math.isfinite(lo) and math.isfinite(hi)):
                return "non_finite"
            if lo < self.lower or hi > self.upper:
                return "out_of_range"
        if self.frame is not None and frame_id not in ("", self.frame):
            return "wrong_frame"
        if stamp_ns == 0:
            return None  # "now, as received"
        if stamp_ns < now_ns - self.max_age_ns:
            return "stale"
        if stamp_ns > max(now_ns, horizon_ns if horizon_ns is not None else now_ns) + \
                self.future_tolerance_ns:
            return "future"
        return None

    def offer(self, values: np.ndarray, frame_id: str, stamp_ns: int, now_ns: int,
              horizon_ns: int | None = None) -> str | None:
        """Check and, if valid, put in force; returns the rejection reason or None."""
        values = np.asarray(values, dtype=float).ravel()
        reason = self.check(values, frame_id, stamp_ns, now_ns, horizon_ns)
        if reason is None:
            self.held = values.copy()
            self.accepted += 1
        else:
            self.rejected[reason] += 1
        return reason

    def describe(self, values: np.ndarray, reason: str) -> str:
        shown = np.array2string(np.asarray(values, float).ravel()[:6], precision=4)
        return (f"rejected {self.name} command ({reason}): {shown}; limits [{self.lower:g}, "
                f"{self.upper:g}], holding the last valid command")

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


@dataclass
class Watchdog:
    """Trips when no valid command arrived for ``timeout_s`` of wall-clock time."""

    timeout_s: float  # 0 disables
    last_valid_s: float | None = None
    tripped: bool = False
    trips: int = 0

    def feed(self, now_s: float) -> None:
        self.last_valid_s = now_s
        self.tripped = False

    def arm(self, now_s: float) -> None:
        """Start timing (from the first real-time tick if no command came yet)."""
        if self.last_valid_s is None:
            self.last_valid_s = now_s

    def check(self, now_s: float) -> bool:
        """True on the transition to tripped."""
        if self.timeout_s <= 0 or self.last_valid_s is None or self.tripped:
            return False
        if now_s - self.last_valid_s > self.timeout_s:
            self.tripped = True
            self.trips += 1
            return True
        return False
