"""Emulated instruments (no rclpy): what an acquisition channel does to a physical signal.

Per channel, in this order: a first-order low-pass of the given bandwidth (the sensor and its
anti-aliasing filter, advanced every tick), sampling at the acquisition rate, additive Gaussian
noise, quantisation to the converter's resolution. Seeded, so lockstep runs repeat exactly.

One model for every producer of readings: the ``rig_sensors`` node (per tick), the synthetic
reference bag (``rig_bridge.synth``, per output row of the in-process simulation) and the
validation, which passes the simulated signals through the same low-pass
(:func:`low_pass`) before comparing them with a recording. The low-pass is the exact response
of the lag to an input linear between two updates, so it hardly depends on the update step.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple

import numpy as np

__all__ = ["Channel", "ChannelSpec", "Acquisition", "DEFAULT_CHANNELS", "DEFAULT_SAMPLE_RATE_HZ",
           "channel_specs", "load_channel_specs", "specs_to_json", "specs_from_json",
           "low_pass", "bandwidths_hz", "InstrumentError"]


class InstrumentError(ValueError):
    """An instrument description that cannot be used (names the source and the key)."""


class ChannelSpec(NamedTuple):
    """One channel's parameters; ``unit`` is the suffix of its ROS parameter names."""

    name: str
    unit: str
    noise_std: float  # standard deviation of the additive noise, in the channel's unit
    resolution: float  # quantisation step (LSB), in the channel's unit; 0: none
    bandwidth_hz: float  # -3 dB bandwidth of the first-order low-pass; 0: none


# Defaults of a typical DC rig acquisition (the rig_sensors node's parameter defaults).
DEFAULT_CHANNELS: tuple[ChannelSpec, ...] = (
    ChannelSpec("ammeter", "a", 0.01, 0.001, 1000.0),
    ChannelSpec("supply_voltage", "v", 0.005, 0.001, 1000.0),
    ChannelSpec("load_cell", "n", 2.0, 0.5, 500.0),
    ChannelSpec("displacement", "m", 2e-6, 1e-6, 200.0),
)
DEFAULT_SAMPLE_RATE_HZ = 1000.0  # [Hz] in simulation time


def _lag_step(y: np.ndarray, u0: np.ndarray, u1: np.ndarray, dt_s: float,
              bandwidth_hz: float) -> np.ndarray:
    """First-order lag advanced by ``dt_s``, the input going linearly from u0 to u1 (exact)."""
    x = 2.0 * math.pi * bandwidth_hz * dt_s
    if x <= 0.0:
        return u1.copy()
    decay = math.exp(-x)
    return u1 + decay * (y - u0) - (1.0 - decay) / x * (u1 - u0)


@dataclass
class Channel:
    """One instrument (possibly one value per pad)."""

    name: str
    noise_std: float  # standard deviation of the additive noise, in the channel's unit
    resolution: float  # quantisation step (LSB), in the channel's unit; 0: none
    bandwidth_hz: float  # -3 dB bandwidth of the first-order low-pass; 0: none
    filtered: np.ndarray | None = None
    last_input: np.ndarray | None = None

    @classmethod
    def of(cls, spec: ChannelSpec) -> "Channel":
        return cls(spec.name, spec.noise_std, spec.resolution, spec.bandwidth_hz)

    def filter(self, value: np.ndarray, dt_s: float) -> None:
        """Advance the low-pass by one tick of ``dt_s`` [s] to the input ``value``."""
        value = np.array(value, dtype=float)
        if self.filtered is None or self.last_input is None or self.bandwidth_hz <= 0:
            self.filtered = value.copy()
        else:
            self.filtered = _lag_step(self.filtered, self.last_input, value, dt_s,
                                      self.bandwidth_hz)
        self.last_input = value

    def read(self, rng: np.random.Generator) -> np.ndarray:
        """One acquired sample of the filtered signal."""
        assert self.filtered is not None
        value = self.filtered + (rng.normal(0.0, self.noise_std, self.filtered.shape)
                                 if self.noise_std > 0 else 0.0)
        if self.resolution > 0:
            value = np.round(value / self.resolution) * self.resolution
        return value


class _Stacked:
    """Every channel's values in one vector (the channels' order), for a whole acquisition's
    filter, noise and quantisation in a few array operations per tick: the same arithmetic,
    element by element, as :meth:`Channel.filter` and :meth:`Channel.read`, and the same noise
    draws (one standard-normal stream, the noisy channels' values in order)."""

    def __init__(self, channels: list[Channel]) -> None:
        filtered, last_input = [], []
        for c in channels:  # each filtered once already
            assert c.filtered is not None and c.last_input is not None
            filtered.append(c.filtered)
            last_input.append(c.last_input)
        self.shapes = [np.shape(f) for f in filtered]
        sizes = [np.size(f) for f in filtered]
        bounds = np.cumsum([0, *sizes])
        self.names = [c.name for c in channels]
        self.slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self.size = int(bounds[-1])

        def per_value(attr: str) -> np.ndarray:
            return np.repeat([getattr(c, attr) for c in channels], sizes).astype(float)
        self.bandwidth_hz = per_value("bandwidth_hz")
        self.noise_std = per_value("noise_std")
        self.resolution = per_value("resolution")
        self.noisy = self.noise_std > 0
        self.n_noisy = int(self.noisy.sum())
        self.quantised = self.resolution > 0
        self.lagged = self.bandwidth_hz > 0
        self.filtered = np.concatenate([np.ravel(f) for f in filtered])
        self.last_input = np.concatenate([np.ravel(u) for u in last_input])
        self._dt_s = math.nan
        self._decay = self._ramp = np.zeros(self.size)
        self._direct = np.ones(self.size, dtype=bool)
        self._any_direct = True

    def filter(self, value: np.ndarray, dt_s: float) -> None:
        if dt_s != self._dt_s:  # the lag's coefficients, as _lag_step computes them
            x = 2.0 * math.pi * self.bandwidth_hz * dt_s
            self._direct = ~(self.lagged & (x > 0.0))  # no filter: the input as it is
            self._any_direct = bool(self._direct.any())
            safe_x = np.where(self._direct, 1.0, x)
            self._decay = np.array([math.exp(-v) for v in safe_x])  # libm's, as _lag_step
            self._ramp = (1.0 - self._decay) / safe_x
            self._dt_s = dt_s
        # u1 + decay (y - u0) - (1 - decay) / x (u1 - u0)
        filtered = value + self._decay * (self.filtered - self.last_input) \
            - self._ramp * (value - self.last_input)
        if self._any_direct:
            filtered[self._direct] = value[self._direct]
        self.filtered = filtered
        self.last_input = value

    def read(self, rng: np.random.Generator) -> np.ndarray:
        if self.n_noisy == self.size:
            value = self.filtered + self.noise_std * rng.standard_normal(self.size)
        else:
            value = self.filtered.copy()
            if self.n_noisy:
                value[self.noisy] += self.noise_std[self.noisy] * \
                    rng.standard_normal(self.n_noisy)
        if self.quantised.all():
            return np.round(value / self.resolution) * self.resolution
        q = self.quantised
        value[q] = np.round(value[q] / self.resolution[q]) * self.resolution[q]
        return value


class Acquisition:
    """Channels sampled together at ``sample_rate_hz`` of simulation time."""

    def __init__(self, channels: list[Channel], sample_rate_hz: float, seed: int) -> None:
        self.channels = {c.name: c for c in channels}
        self.period_ns = int(round(1e9 / sample_rate_hz))
        self.rng = np.random.default_rng(seed)
        self.next_ns = 0
        self.sequence = 0
        self._stacked: _Stacked | None = None

    def update(self, t_ns: int, dt_s: float, values: dict[str, np.ndarray]
               ) -> dict[str, np.ndarray] | None:
        """Filter every channel; return a sample when one is due at ``t_ns``."""
        stacked = self._stacked
        if stacked is not None and values.keys() == self.channels.keys():
            stacked.filter(np.concatenate([np.ravel(values[n]) for n in stacked.names])
                           .astype(float, copy=False), dt_s)
        else:  # the first update fixes the channels' sizes: one vector from then on
            if stacked is not None:
                self._unstack(stacked)
            for name, value in values.items():
                self.channels[name].filter(value, dt_s)
            if values.keys() == self.channels.keys():
                self._stacked = stacked = _Stacked(list(self.channels.values()))
            else:
                self._stacked = stacked = None
        if t_ns < self.next_ns:
            return None
        self.next_ns += self.period_ns
        if self.next_ns <= t_ns:  # a tick longer than the sample period: sample once per tick
            self.next_ns = t_ns + self.period_ns
        self.sequence += 1
        if stacked is None:
            return {name: c.read(self.rng) for name, c in self.channels.items()}
        sample = stacked.read(self.rng)
        return {name: sample[part].reshape(shape) for name, part, shape in
                zip(stacked.names, stacked.slices, stacked.shapes, strict=True)}

    def _unstack(self, stacked: _Stacked) -> None:
        """Back to the channels' own state (an update with other channels)."""
        for name, part, shape in zip(stacked.names, stacked.slices, stacked.shapes,
                                     strict=True):
            channel = self.channels[name]
            channel.filtered = stacked.filtered[part].reshape(shape).copy()
            channel.last_input = stacked.last_input[part].reshape(shape).copy()


def low_pass(t_s: np.ndarray, values: np.ndarray, bandwidth_hz: float) -> np.ndarray:
    """The channel's low-pass applied to a whole signal sampled at ``t_s`` [s] (rows), the
    same recursion as :meth:`Channel.filter`, starting at the first value; no noise."""
    values = np.asarray(values, dtype=float)
    if bandwidth_hz <= 0 or len(t_s) < 2:
        return values.copy()
    out = np.empty_like(values)
    out[0] = values[0]
    dts = np.diff(t_s)
    for k in range(1, len(values)):
        out[k] = _lag_step(out[k - 1], values[k - 1], values[k], float(dts[k - 1]), bandwidth_hz)
    return out


def channel_specs(params: Mapping[str, Any], *, where: str = "parameters") -> list[ChannelSpec]:
    """Channel specs from rig_sensors parameters (``ammeter.noise_std_a``, ..., nested dicts
    as in a ROS parameter file or dotted keys); missing keys keep the defaults."""
    flat: dict[str, Any] = {}

    def walk(prefix: str, obj: Mapping[str, Any]) -> None:
        for key, value in obj.items():
            name = f"{prefix}{key}"
            if isinstance(value, Mapping):
                walk(name + ".", value)
            else:
                flat[name] = value

    walk("", params)
    specs = []
    for spec in DEFAULT_CHANNELS:
        values = []
        for field, default in (("noise_std", spec.noise_std), ("resolution", spec.resolution),
                               ("bandwidth", spec.bandwidth_hz)):
            key = (f"{spec.name}.bandwidth_hz" if field == "bandwidth"
                   else f"{spec.name}.{field}_{spec.unit}")
            value = flat.get(key, default)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value) or value < 0:
                raise InstrumentError(f"{where}: {key}: expected a finite number >= 0, "
                                      f"found {value!r}.")
            values.append(float(value))
        specs.append(ChannelSpec(spec.name, spec.unit, *values))
    return specs


def load_channel_specs(path: Path | str, node: str = "rig_sensors"
                       ) -> tuple[list[ChannelSpec], float]:
    """(channel specs, sample rate [Hz]) from a ROS 2 parameter file's ``node`` section
    (e.g. config/rig.params.yaml)."""
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise InstrumentError(f"{path}: cannot read: {exc.strerror or exc}.") from None
    except yaml.YAMLError as exc:
        raise InstrumentError(f"{path}: not YAML: {exc}".split("\n")[0]) from None
    section = doc.get(node) if isinstance(doc, dict) else None
    params = section.get("ros__parameters") if isinstance(section, dict) else None
    if not isinstance(params, dict):
        raise InstrumentError(f"{path}: no '{node}: ros__parameters:' section.")
    rate = params.get("sample_rate_hz", DEFAULT_SAMPLE_RATE_HZ)
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
        raise InstrumentError(f"{path}: {node}.sample_rate_hz: expected a number > 0, "
                              f"found {rate!r}.")
    return channel_specs(params, where=f"{path}: {node}"), float(rate)


def specs_to_json(specs: Iterable[ChannelSpec], sample_rate_hz: float) -> str:
    """The description a bag carries in its metadata (``custom_data: instruments``), with the
    rig_sensors parameter names."""
    doc: dict[str, Any] = {"sample_rate_hz": sample_rate_hz}
    for s in specs:
        doc[s.name] = {f"noise_std_{s.unit}": s.noise_std, f"resolution_{s.unit}": s.resolution,
                       "bandwidth_hz": s.bandwidth_hz}
    return json.dumps(doc, sort_keys=True)


def specs_from_json(text: str, *, where: str = "instruments") -> list[ChannelSpec]:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InstrumentError(f"{where}: not JSON ({exc.msg}).") from None
    if not isinstance(doc, dict):
        raise InstrumentError(f"{where}: expected a JSON object.")
    return channel_specs(doc, where=where)


def bandwidths_hz(specs: Iterable[ChannelSpec]) -> dict[str, float]:
    return {s.name: s.bandwidth_hz for s in specs}
