"""Real time that degrades, never stalls: the separate-process graph at 1 kHz, rate factor 1,
with a CPU hog on every core beside it for a bounded time. Whatever the load the clock keeps
ticking and keeps its housekeeping (latched status, /diagnostics) going, reports the overruns
at ERROR, and applies its overrun_policy: continue (late), slow_down (a lower rate factor),
fault (STATE_FAULT, the supply de-energised)."""
from __future__ import annotations

import os
import time

import pytest

from graph_helpers import DEADLINE_S, diagnostics, latest, params_file, start_nodes

pytestmark = [pytest.mark.ros, pytest.mark.slow]

HOG_S = 8.0  # [s] wall time of the CPU hog
STATUS_GAP_S = 2.0  # [s] longest gap between latched statuses (published every 0.5 s)
DIAGNOSTICS_GAP_S = 3.0  # [s] longest gap between the clock's diagnostics (every 1 s)
HOG = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


def _gaps(stamps: list[float]) -> float:
    return max((b - a for a, b in zip(stamps[:-1], stamps[1:], strict=True)),
               default=float("inf"))


@pytest.mark.parametrize("policy", ["continue", "slow_down", "fault"])
def test_real_time_under_a_cpu_hog_keeps_ticking_and_reports_overruns(graph, probe, tmp_path,
                                                                       policy):
    from magbrake_msgs.msg import ClockStatus
    from magbrake_sim.nodes.topics import CLOCK_STATUS

    status = latest(probe, ClockStatus, CLOCK_STATUS)
    diag = diagnostics(probe)
    external = {"command_mode": "latest"}  # an external controller's (none here: watchdog)
    start_nodes(graph, params_file(
        tmp_path, "rt.params.yaml",
        clock={"mode": "realtime", "rate_factor": 1.0, "dt_s": 0.001, "end_time_s": 1000.0,
               "overrun_policy": policy},
        supply_circuit=external, pad_dynamics=external, test_sequence={"enabled": False}),
        log_level="warn")
    # (with overrun_policy fault the graph may fault before the hog: 1 kHz in separate
    # processes is beyond this machine even unloaded)
    probe.spin_until(lambda: status["msg"] is not None and "clock" in diag and (
        status["msg"].tick > 100 or status["msg"].state == ClockStatus.STATE_FAULT),
        DEADLINE_S * 2, "the real-time graph ticking")
    for core in range(os.cpu_count() or 1):
        graph.start(f"hog{core}", "-c", HOG.format(s=HOG_S))
    statuses: list[tuple[float, int, int, float]] = []  # wall, tick, state, paced rate factor
    clock_diagnostics: list[tuple[float, int, str]] = []  # wall, level, message
    seen = {"status": None, "diag": None}

    def watch() -> bool:
        now = time.monotonic()
        if status["msg"] is not seen["status"]:
            seen["status"] = msg = status["msg"]
            statuses.append((now, msg.tick, msg.state, msg.rate_factor))
        if diag["clock"] is not seen["diag"]:
            seen["diag"] = d = diag["clock"]
            clock_diagnostics.append((now, d["level"], d["message"]))
        return status["msg"].state == ClockStatus.STATE_FAULT or now > end
    end = time.monotonic() + HOG_S
    probe.spin_until(watch, HOG_S + DEADLINE_S, "the hog's time")
    if policy == "fault":
        probe.spin_until(lambda: diag["clock"]["level"] == 2, DEADLINE_S, "ERROR on the fault")
        fault = status["msg"].fault
        assert "real time not held" in fault and "overrun_policy fault" in fault, fault
        probe.spin_until(lambda: diag.get("supply_circuit", {}).get("clock_fault"), DEADLINE_S,
                         "the supply's diagnostics on the fault")
        assert diag["supply_circuit"]["armed"] == "False" and \
            diag["supply_circuit"]["level"] == 2, diag["supply_circuit"]
        return
    errors = [m for _, level, m in clock_diagnostics if level == 2]
    assert any("real time not held" in m for m in errors), clock_diagnostics
    # The housekeeping kept running under the load: status and diagnostics on time.
    assert _gaps([w for w, *_ in statuses]) <= STATUS_GAP_S, statuses
    assert _gaps([w for w, *_ in clock_diagnostics]) <= DIAGNOSTICS_GAP_S, clock_diagnostics
    # It kept ticking, through the hog and after it.
    ticks = [t for _, t, *_ in statuses]
    assert ticks[-1] > ticks[0] + 100, statuses
    every_2_s = ticks[::4]  # statuses come every 0.5 s
    assert all(b > a for a, b in zip(every_2_s[:-1], every_2_s[1:], strict=True)), statuses
    tick = status["msg"].tick
    probe.spin_until(lambda: status["msg"].tick > tick + 100, DEADLINE_S,
                     "ticks after the hog")
    assert status["msg"].state == ClockStatus.STATE_RUNNING
    if policy == "slow_down":
        assert min(r for *_, r in statuses) < 1.0, statuses
    else:
        assert {r for *_, r in statuses} == {1.0}, statuses


def test_housekeeping_runs_from_the_pace_and_acknowledgement_callbacks(ros_env):
    """The clock's housekeeping (status, re-sends, timeouts, diagnostics) runs from its pace
    timer's and its acknowledgements' callbacks when due, not only from its own timer, which
    a busy events executor can starve: here no executor runs the node's timers at all."""
    import rclpy
    from rclpy.parameter import Parameter

    from magbrake_msgs.msg import StepDone
    from magbrake_sim.nodes.clock import HOUSEKEEPING_PERIOD_S, ClockNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = ClockNode(context=context, parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("autostart", value=False)])
    try:
        for callback in (node._pace, lambda: node._on_done(StepDone(node="em_solver", tick=0))):
            before = node._last_housekeeping
            time.sleep(2 * HOUSEKEEPING_PERIOD_S)
            callback()
            assert node._last_housekeeping > before
            again = node._last_housekeeping
            callback()  # not due yet: once per period, whatever the callback rate
            assert node._last_housekeeping == again
    finally:
        node.destroy_node()
        context.try_shutdown()
