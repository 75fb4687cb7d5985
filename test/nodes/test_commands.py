"""Command validation, watchdog, instruments, frames, message reuse: the plain parts of the nodes
(no ROS graph)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from magbrake_sim.nodes.commands import CommandGate, Watchdog
from magbrake_sim.nodes.instruments import DEFAULT_CHANNELS, Acquisition, Channel

MS = 1_000_000  # [ns]


def _gate() -> CommandGate:
    return CommandGate("actuator_force", -100.0, 100.0, held=np.zeros(2), length=2, frame="rail",
                       max_age_ns=500 * MS, future_tolerance_ns=1 * MS)


@pytest.mark.parametrize("values, frame, stamp_ms, reason", [
    ([np.nan, 0.0], "rail", 1000, "non_finite"),
    ([np.inf, 0.0], "rail", 1000, "non_finite"),
    ([-np.inf, 0.0], "rail", 1000, "non_finite"),
    ([100.5, 0.0], "rail", 1000, "out_of_range"),
    ([0.0, -1e9], "rail", 1000, "out_of_range"),
    ([1.0, 2.0], "world", 1000, "wrong_frame"),
    ([1.0, 2.0, 3.0], "rail", 1000, "wrong_length"),
    ([1.0, 2.0], "rail", 400, "stale"),
    ([1.0, 2.0], "rail", 1002, "future"),
])
def test_bad_commands_are_rejected_counted_and_the_last_valid_one_held(values, frame, stamp_ms,
                                                                       reason):
    gate = _gate()
    assert gate.offer(np.array([5.0, -5.0]), "rail", 1000 * MS, 1000 * MS) is None
    assert gate.offer(np.array(values), frame, stamp_ms * MS, 1000 * MS) == reason
    assert gate.rejected[reason] == 1 and gate.rejected_total == 1 and gate.accepted == 1
    np.testing.assert_array_equal(gate.held, [5.0, -5.0])


def test_limits_are_inclusive_and_recent_stamps_pass():
    gate = _gate()
    assert gate.offer(np.array([100.0, -100.0]), "rail", 501 * MS, 1000 * MS) is None
    np.testing.assert_array_equal(gate.held, [100.0, -100.0])


def test_watchdog_trips_once_after_the_timeout_and_recovers_on_a_valid_command():
    dog = Watchdog(timeout_s=0.5)
    dog.arm(10.0)
    assert not dog.check(10.4)
    assert dog.check(10.6) and dog.tripped and dog.trips == 1
    assert not dog.check(11.0)  # reported once
    dog.feed(11.1)
    assert not dog.tripped
    assert Watchdog(timeout_s=0.0).check(1e9) is False  # disabled


def test_acquisition_filters_samples_adds_noise_and_quantises_reproducibly():
    def run() -> list[np.ndarray]:
        acq = Acquisition([Channel("x", noise_std=0.01, resolution=0.001, bandwidth_hz=100.0)],
                          sample_rate_hz=250.0, seed=7)
        out = []
        for n in range(100):  # 1 ms ticks, unit step input
            sample = acq.update(n * MS, 1e-3, {"x": np.array([1.0])})
            if sample is not None:
                out.append(sample["x"])
        return out

    a, b = run(), run()
    assert len(a) == 25  # 250 Hz over 0.1 s
    np.testing.assert_array_equal(np.concatenate(a), np.concatenate(b))
    values = np.concatenate(a)
    np.testing.assert_allclose(values / 0.001, np.round(values / 0.001), atol=1e-9)
    # First-order lag at 100 Hz: after 96 ms the step has settled well within the noise.
    assert abs(values[-1] - 1.0) < 0.05


def test_quaternion_matches_the_core_rotation():
    from magbrake_sim.mechanics import rotation_matrices
    from magbrake_sim.nodes.pad_dynamics import quaternion_of

    angles = np.array([[0.01, -0.02, 0.03]])
    x, y, z, w = quaternion_of(*angles[0])
    assert math.isclose(x * x + y * y + z * z + w * w, 1.0)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(r, rotation_matrices(angles)[0], atol=1e-12)


def test_message_ring_refills_a_message_only_after_the_ticks_kept_for_resending():
    from magbrake_msgs.msg import CircuitState
    from magbrake_sim.nodes.common import (
        MAX_LOOKAHEAD_TICKS,
        RESEND_MARGIN_TICKS,
        RING_TICKS,
        MessageRing,
        farray,
        set_stamp,
        time_ns_of,
    )

    assert RING_TICKS > MAX_LOOKAHEAD_TICKS + RESEND_MARGIN_TICKS
    ring = MessageRing(CircuitState)
    first = ring.at(5, tick=5, pad_current_a=farray([1.0, 2.0]))
    set_stamp(first.header, 5 * MS + 3 * 1_000_000_000)
    kept = {ring.at(k, tick=k) is first for k in range(6, 5 + RING_TICKS)}
    assert kept == {False}  # no other tick within the ring reuses it
    assert first.tick == 5 and list(first.pad_current_a) == [1.0, 2.0]
    assert time_ns_of(first.header.stamp) == 5 * MS + 3 * 1_000_000_000
    again = ring.at(5 + RING_TICKS, tick=5 + RING_TICKS)
    assert again is first and again.tick == 5 + RING_TICKS


MIXED_CHANNELS = [("ammeter", 0.01, 0.001, 1000.0), ("supply_voltage", 0.0, 0.001, 0.0),
                  ("load_cell", 2.0, 0.0, 500.0), ("displacement", 2e-6, 1e-6, 200.0)]
DEFAULT_SPECS = [(c.name, c.noise_std, c.resolution, c.bandwidth_hz) for c in DEFAULT_CHANNELS]


@pytest.mark.parametrize("specs", [MIXED_CHANNELS, DEFAULT_SPECS], ids=["mixed", "defaults"])
def test_acquisition_in_one_vector_equals_the_channels_one_by_one(specs):
    """The acquisition filters, samples and quantises all channels as one vector after its
    first update; the readings must be bitwise those of each channel's own filter and read
    (the same noise stream): with a channel of every kind (unfiltered, noiseless, unquantised,
    one value per pad), and with the defaults (every channel filtered, noisy, quantised)."""

    def channels():
        return [Channel(n, noise_std=s, resolution=r, bandwidth_hz=b) for n, s, r, b in specs]
    fast = Acquisition(channels(), 1000.0, seed=3)
    slow_channels = {c.name: c for c in channels()}
    rng = np.random.default_rng(3)
    signal = np.random.default_rng(11)
    dt_s, compared = 5e-4, 0
    for k in range(2000):
        values = {"ammeter": np.array([40.0 + signal.normal()]),
                  "supply_voltage": np.array([24.0 - 0.01 * k]),
                  "load_cell": signal.normal(5000.0, 50.0, 10),
                  "displacement": signal.normal(1e-3, 1e-5, 10)}
        if k in (700, 701, 1300):  # now and then an update of some channels only
            values = {"ammeter": values["ammeter"], "load_cell": values["load_cell"]}
        t_ns = int(round(k * dt_s * 1e9))
        sample = fast.update(t_ns, dt_s, values)
        for name, value in values.items():
            slow_channels[name].filter(value, dt_s)
        if sample is not None:
            expected = {n: c.read(rng) for n, c in slow_channels.items()}
            for name in expected:
                np.testing.assert_array_equal(sample[name], expected[name], err_msg=name)
            compared += 1
    assert compared == 1000  # every other tick at 1 kHz sampling of 0.5 ms ticks
