"""The clock's start for a passive subscriber (start_after_subscribers): autostart waits until
the named node subscribes to the tick topic and every per-tick output, without waiting for it
tick by tick."""
from __future__ import annotations

import time

import pytest

from graph_helpers import DEADLINE_S, latest, params_file, start_nodes

pytestmark = pytest.mark.ros

IDLE_WATCH_S = 3.0  # [s] the clock is watched this long staying idle


def test_autostart_waits_for_a_passive_subscriber_that_is_not_waited_for_per_tick(
        graph, probe, tmp_path):
    from magbrake_msgs.msg import CircuitState, ClockStatus, MagneticState, PadState, Tick
    from magbrake_sim.nodes.qos import qos_of
    from magbrake_sim.nodes.topics import (
        CIRCUIT_STATE,
        CLOCK_STATUS,
        MAGNETIC_STATE,
        PAD_STATE,
        TICK,
    )

    status = latest(probe, ClockStatus, CLOCK_STATUS)
    start_nodes(graph, params_file(tmp_path, "observer.params.yaml", clock={
        "end_time_s": 100.0, "start_after_subscribers": [probe.get_name()]}), log_level="warn")
    probe.spin_until(lambda: status["msg"] is not None, DEADLINE_S * 2, "the clock's status")
    end = time.monotonic() + IDLE_WATCH_S
    probe.spin_until(lambda: time.monotonic() > end, IDLE_WATCH_S + 1, "the watch")
    assert status["msg"].state == ClockStatus.STATE_IDLE  # waits for the probe's subscriptions
    circuit = latest(probe, CircuitState, CIRCUIT_STATE)
    for msg_type, topic in ((Tick, TICK), (MagneticState, MAGNETIC_STATE),
                            (PadState, PAD_STATE)):
        probe.create_subscription(msg_type, topic.name, lambda _: None, qos_of(topic))
    # Started, and running on although the probe never acknowledges a tick.
    probe.spin_until(lambda: status["msg"].state == ClockStatus.STATE_RUNNING and
                     status["msg"].tick > 100, DEADLINE_S, "the graph started and ticking")
    assert circuit["all"][0].tick == 0  # the subscriber got tick 0
    assert probe.get_name() not in status["msg"].participants
