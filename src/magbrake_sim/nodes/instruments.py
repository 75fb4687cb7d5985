"""Emulated instruments (no rclpy): what an acquisition channel does to a physical signal.

Per channel, in this order: a first-order low-pass of the given bandwidth (the sensor and its
anti-aliasing filter, advanced every tick), sampling at the acquisition rate, additive Gaussian
noise, quantisation to the converter's resolution. Seeded, so lockstep runs repeat exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Channel", "Acquisition"]


@dataclass
class Channel:
    """One instrument (possibly one value per pad)."""

    name: str
    noise_std: float  # standard deviation of the additive noise, in the channel's unit
    resolution: float  # quantisation step (LSB), in the channel's unit; 0: none
    bandwidth_hz: float  # -3 dB bandwidth of the first-order low-pass; 0: none
    filtered: np.ndarray | None = None

    def filter(self, value: np.ndarray, dt_s: float) -> None:
        """Advance the low-pass by one tick (exact discretisation of a first-order lag)."""
        value = np.asarray(value, dtype=float)
        if self.filtered is None or self.bandwidth_hz <= 0:
            self.filtered = value.copy()
            return
        alpha = 1.0 - math.exp(-2.0 * math.pi * self.bandwidth_hz * dt_s)
        self.filtered = self.filtered + alpha * (value - self.filtered)

    def read(self, rng: np.random.Generator) -> np.ndarray:
        """One acquired sample of the filtered signal."""
        assert self.filtered is not None
        value = self.filtered + (rng.normal(0.0, self.noise_std, self.filtered.shape)
                                 if self.noise_std > 0 else 0.0)
        if self.resolution > 0:
            value = np.round(value / self.resolution) * self.resolution
        return value


class Acquisition:
    """Channels sampled together at ``sample_rate_hz`` of simulation time."""

    def __init__(self, channels: list[Channel], sample_rate_hz: float, seed: int) -> None:
        self.channels = {c.name: c for c in channels}
        self.period_ns = int(round(1e9 / sample_rate_hz))
        self.rng = np.random.default_rng(seed)
        self.next_ns = 0
        self.sequence = 0

    def update(self, t_ns: int, dt_s: float, values: dict[str, np.ndarray]
               ) -> dict[str, np.ndarray] | None:
        """Filter every channel; return a sample when one is due at ``t_ns``."""
        for name, value in values.items():
            self.channels[name].filter(value, dt_s)
        if t_ns < self.next_ns:
            return None
        self.next_ns += self.period_ns
        if self.next_ns <= t_ns:  # a tick longer than the sample period: sample once per tick
            self.next_ns = t_ns + self.period_ns
        self.sequence += 1
        return {name: c.read(self.rng) for name, c in self.channels.items()}
