"""The single-node real-time rig (``realtime_rig``) and its schedule: pacing policies, what a
controller's commands do (stamp and frame rules, limits set at run time), safe states of the
lifecycle, reporting under a CPU hog, and a clean Ctrl-C. The controller side is a plain rclpy
node in the test (no project code in the loop)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from magbrake_sim.nodes.commands import CommandGate
from magbrake_sim.nodes.schedule import TickSchedule

MS = 1_000_000


# -- the schedule, without ROS ------------------------------------------------------------
def test_continue_keeps_the_schedule_and_re_anchors_only_beyond_the_lag_limit():
    s = TickSchedule(1e-3, 1.0, "continue", max_lag_ticks=10)
    s.start(1, now_s=100.0)
    s.before_tick(1, 100.005)  # 5 ticks late: caught up by computing back to back
    assert s.due_s(2) == pytest.approx(100.001) and s.reanchors == 0
    assert s.published(1, 100.0055) == pytest.approx(0.0055)
    assert s.overruns == 1
    s.before_tick(2, 100.020)  # 19 ticks late: beyond the limit, re-anchored at now
    assert s.due_s(2) == pytest.approx(100.020) and s.reanchors == 1
    assert s.published(2, 100.0203) == pytest.approx(0.0003) and s.overruns == 1


def test_slow_down_re_anchors_at_once_so_readings_stay_fresh():
    s = TickSchedule(1e-3, 0.5, "slow_down", max_lag_ticks=100)
    assert s.period_s == pytest.approx(2e-3)
    s.start(1, now_s=0.0)
    s.before_tick(1, 0.0015)  # within a period: on schedule
    assert s.reanchors == 0
    s.before_tick(2, 0.0070)  # 5 ms late at a 2 ms period: re-anchored
    assert s.reanchors == 1 and s.due_s(3) == pytest.approx(0.0090)


def test_latency_percentiles_and_the_recent_window():
    s = TickSchedule(1e-3, 1.0)
    s.start(1, 0.0)
    for k in range(1, 101):
        s.published(k, s.due_s(k) + (0.0005 if k <= 98 else 0.003))
    p50, p99 = s.latency.percentiles_s(0.5, 0.99)
    bin_s = s.period_s / 100  # percentiles are upper bin edges
    assert p50 == pytest.approx(0.0005, abs=1.5 * bin_s) and \
        p99 == pytest.approx(0.003, abs=1.5 * bin_s)
    window = s.window.take()
    assert (window.ticks, window.overruns) == (100, 2)
    assert window.overrun_fraction == pytest.approx(0.02)
    assert s.window.ticks == 0 and s.overruns == 2  # the window restarts, the total stays
    with pytest.raises(ValueError, match="overrun policy"):
        TickSchedule(1e-3, 1.0, "wait")


# -- the command rules, without ROS -------------------------------------------------------
def test_housekeeping_goes_out_in_the_slack_and_still_without_one():
    from magbrake_sim.nodes.realtime_rig import HOUSEKEEPING_SLACK_S, PeriodicTask, run_due

    ran: list[str] = []
    status = PeriodicTask(0.5, lambda: ran.append("status"), start_s=0.0)
    diagnostics = PeriodicTask(1.0, lambda: ran.append("diagnostics"), start_s=0.0)
    tasks = [status, diagnostics]
    roomy, tight = 2 * HOUSEKEEPING_SLACK_S, 0.5 * HOUSEKEEPING_SLACK_S
    assert not run_due(tasks, 0.49, roomy) and ran == []  # not due yet
    assert not run_due(tasks, 0.6, tight) and ran == []  # due, but it would delay a tick
    assert run_due(tasks, 0.6, roomy) and ran == ["status"]
    assert status.due_s == 1.0  # on its period, not from when it ran
    assert run_due(tasks, 1.0, roomy) and ran == ["status", "status"]  # one per slack
    assert run_due(tasks, 1.0, roomy) and ran == ["status", "status", "diagnostics"]
    assert not run_due(tasks, 1.2, roomy)
    # A rig without slack: a task still goes out once it is a period overdue, and the next
    # one is a period later (no burst to catch up).
    ran.clear()
    late = PeriodicTask(1.0, lambda: ran.append("late"), start_s=0.0)
    assert not run_due([late], 1.9, 0.0) and ran == []
    assert run_due([late], 2.0, 0.0) and ran == ["late"]
    assert late.due_s == 3.0
    assert not run_due([late], 2.1, roomy)


def test_zero_stamp_means_now_and_a_lagging_graphs_own_clock_is_not_future():
    gate = CommandGate("supply_voltage", -60.0, 60.0, held=np.zeros(1), length=1, frame="rail",
                       max_age_ns=500 * MS, future_tolerance_ns=1 * MS)
    assert gate.offer(np.array([10.0]), "", 0, now_ns=5000 * MS) is None  # ros2 topic pub
    # The graph announced /clock up to 5016 ms while computing 5000 ms: a controller stamping
    # with its /clock is within the horizon, not in the future.
    assert gate.offer(np.array([11.0]), "", 5016 * MS, 5000 * MS, horizon_ns=5016 * MS) is None
    assert gate.offer(np.array([12.0]), "", 5018 * MS, 5000 * MS, horizon_ns=5016 * MS) == \
        "future"
    assert gate.offer(np.array([13.0]), "base_link", 0, 5000 * MS) == "wrong_frame"
    assert gate.offer(np.array([14.0]), "rail", 4400 * MS, 5000 * MS) == "stale"
    assert gate.held.tolist() == [11.0]


# -- the node ----------------------------------------------------------------------------

def _start(graph: Any, *params: str) -> subprocess.Popen:
    args = ["-m", "magbrake_sim.nodes.realtime_rig", "--ros-args", "-p", "model:=lumped",
            "-p", "realtime_priority:=0"]
    for p in params:
        args += ["-p", p]
    return graph.start("realtime_rig", *args)


class _Controller:
    """What a controller writer has: the rig's message types and rclpy, nothing else."""

    def __init__(self, probe: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import DurabilityPolicy, QoSProfile

        from magbrake_msgs.msg import CircuitState, ClockStatus, SupplyCommand

        self.probe = probe
        self.status: Any = None
        self.circuit: list[Any] = []
        self.diagnostics: list[Any] = []
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        probe.create_subscription(ClockStatus, "/magbrake/clock/status",
                                  lambda m: setattr(self, "status", m), latched)
        probe.create_subscription(CircuitState, "/magbrake/circuit/state",
                                  self.circuit.append, QoSProfile(depth=1000))
        probe.create_subscription(
            DiagnosticArray, "/diagnostics",
            lambda m: self.diagnostics.extend(s for s in m.status
                                              if s.name.endswith("realtime_rig")), 10)
        self.pub = probe.create_publisher(SupplyCommand, "/magbrake/command/supply_voltage", 10)
        self.SupplyCommand = SupplyCommand
        self.ClockStatus = ClockStatus

    def wait_running(self) -> None:
        self.probe.spin_until(lambda: self.status is not None and
                              self.status.state == self.ClockStatus.STATE_RUNNING and
                              self.pub.get_subscription_count() > 0, 90.0, "the rig running")

    def send(self, volts: float, stamp_ns: int = 0, frame: str = "") -> None:
        cmd = self.SupplyCommand(supply_voltage_v=volts)
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        cmd.header.frame_id = frame
        self.pub.publish(cmd)

    def applied_after(self, seconds: float) -> Any:
        """The newest circuit state after ``seconds`` of wall time."""
        self.circuit.clear()
        deadline = time.monotonic() + seconds
        self.probe.spin_until(lambda: time.monotonic() > deadline and bool(self.circuit),
                              seconds + 10.0, "circuit states")
        return self.circuit[-1]

    def call(self, service_type: Any, name: str, request: Any) -> Any:
        client = self.probe.create_client(service_type, name)
        self.probe.spin_until(client.service_is_ready, 30.0, f"service {name}")
        future = client.call_async(request)
        self.probe.spin_until(future.done, 30.0, f"answer of {name}")
        return future.result()


@pytest.mark.ros
@pytest.mark.slow
def test_unstamped_commands_apply_limits_set_at_run_time_bound_them(graph, probe):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    proc = _start(graph, "watchdog_timeout_s:=0.0")  # commands here are seconds apart
    ctl = _Controller(probe)
    ctl.wait_running()
    ctl.send(20.0)  # zero stamp: "now, as received" (what `ros2 topic pub` sends)
    state = ctl.applied_after(0.3)
    assert state.supply_voltage_v == pytest.approx(20.0)
    assert state.ammeter_current_a > 5.0  # energised
    assert state.command_stamp.sec or state.command_stamp.nanosec  # echoed: in force
    ctl.send(20.0, frame="base_link")  # refused; the 20 V held stays in force
    limit = Parameter(name="max_supply_voltage_v", value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=10.0))
    answer = ctl.call(SetParameters, "/realtime_rig/set_parameters",
                      SetParameters.Request(parameters=[limit]))
    assert answer.results[0].successful
    # The held 20 V is bounded from the next tick on; a 35 V command is refused.
    assert ctl.applied_after(0.2).supply_voltage_v == pytest.approx(10.0)
    ctl.send(35.0)
    assert ctl.applied_after(0.2).supply_voltage_v == pytest.approx(10.0)
    ctl.send(4.0)
    assert ctl.applied_after(0.2).supply_voltage_v == pytest.approx(4.0)
    ctl.probe.spin_until(lambda: any(
        {kv.key: kv.value for kv in d.values}.get("supply_voltage_rejected_wrong_frame") == "1"
        and {kv.key: kv.value for kv in d.values}.get("supply_voltage_rejected_out_of_range")
        == "1" for d in ctl.diagnostics), 10.0, "the rejections on /diagnostics")
    graph.stop(proc)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("transition", ["deactivate", "shutdown"])
def test_leaving_active_de_energises_the_supply(graph, probe, transition):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    proc = _start(graph, "watchdog_timeout_s:=0.0")
    ctl = _Controller(probe)
    ctl.wait_running()
    ctl.send(24.0)
    energised = ctl.applied_after(0.5)
    assert energised.supply_voltage_v == pytest.approx(24.0) and \
        energised.ammeter_current_a > 20.0
    ids = {"deactivate": [Transition.TRANSITION_DEACTIVATE],
           # shutdown from active: deactivate, then the active-shutdown transition
           "shutdown": [Transition.TRANSITION_ACTIVE_SHUTDOWN]}[transition]
    for transition_id in ids:
        answer = ctl.call(ChangeState, "/realtime_rig/change_state",
                          ChangeState.Request(transition=Transition(id=transition_id)))
        assert answer.success
    ctl.send(24.0)  # a controller still commanding: the disarmed rig ignores it
    safe = ctl.applied_after(1.0)
    assert safe.supply_voltage_v == 0.0
    assert safe.command_stamp.sec == 0 and safe.command_stamp.nanosec == 0
    assert safe.ammeter_current_a < 0.05 * energised.ammeter_current_a  # decayed
    graph.stop(proc)
    log = graph.log(proc)
    assert "disarmed, supply at 0 V" in log


@pytest.mark.ros
@pytest.mark.slow
def test_under_a_cpu_hog_it_keeps_ticking_and_reports_overruns_at_error(graph, probe):
    # A tick of 0.1 ms at rate factor 1 cannot be kept on this machine, whatever the load:
    # the rig must keep ticking late (continue re-anchors) and say so at ERROR.
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        proc = _start(graph, "dt_s:=0.0001")
        ctl = _Controller(probe)
        ctl.wait_running()
        first = ctl.status.tick
        ctl.probe.spin_until(lambda: len(ctl.diagnostics) >= 3, 30.0, "three diagnostics")
        time.sleep(1.0)
        ctl.probe.spin_until(lambda: ctl.status.tick > first + 1000, 30.0, "ticks going on")
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    errors = [d for d in ctl.diagnostics if d.level == b"\x02"]
    assert errors, [d.message for d in ctl.diagnostics]
    assert "cannot keep real time" in errors[-1].message
    values = {kv.key: kv.value for kv in errors[-1].values}
    assert int(values["recent_overruns"]) > 0 and float(values["achieved_rate_factor"]) < 0.99
    graph.stop(proc)


@pytest.mark.ros
@pytest.mark.slow
def test_sigint_exits_zero_de_energised_without_traceback(graph, probe):
    proc = _start(graph)
    ctl = _Controller(probe)
    ctl.wait_running()
    ctl.send(24.0)
    assert ctl.applied_after(0.3).ammeter_current_a > 5.0
    os.killpg(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=20) == 0
    log = graph.log(proc)
    assert "interrupted: supply de-energised" in log
    for bad in ("Traceback", "Aborted", "terminate called", "context is invalid"):
        assert bad not in log, log
    graph.stop(proc)


@pytest.mark.ros
@pytest.mark.slow
def test_the_example_controller_holds_its_set_point_in_real_time(graph, probe):
    from pathlib import Path

    example = Path(__file__).resolve().parents[2] / "examples" / "brake_controller.py"
    proc = _start(graph)
    ctl = _Controller(probe)
    ctl.wait_running()
    controller = graph.start("brake_controller", str(example), "--ros-args", "-p",
                             "setpoint_a:=30.0")
    ctl.probe.spin_until(lambda: bool(ctl.circuit) and ctl.circuit[-1].supply_voltage_v > 0,
                         60.0, "the controller's first command applied")
    settled = ctl.applied_after(3.0)
    assert settled.ammeter_current_a == pytest.approx(30.0, rel=0.01)
    graph.stop(controller)
    graph.stop(proc)


@pytest.mark.ros
@pytest.mark.slow
def test_a_raised_limit_takes_effect_after_the_watchdog_tripped_on_refused_commands(graph, probe):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    def set_limit(volts: float) -> None:
        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=volts)
        answer = ctl.call(SetParameters, "/realtime_rig/set_parameters", SetParameters.Request(
            parameters=[Parameter(name="max_supply_voltage_v", value=value)]))
        assert answer.results[0].successful

    proc = _start(graph, "watchdog_timeout_s:=0.3")
    ctl = _Controller(probe)
    ctl.wait_running()
    set_limit(5.0)
    for _ in range(10):  # refused as out of range: no valid command, the watchdog trips
        ctl.send(10.0)
        ctl.applied_after(0.05)
    assert ctl.applied_after(0.1).supply_voltage_v == 0.0
    set_limit(60.0)
    # A controller keeps sending: the first command the rig receives after the change is in
    # force (within the watchdog's 0.3 s of it, whatever the machine's load).
    applied = []
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline and not applied:
        ctl.send(10.0)
        applied = [c.supply_voltage_v for c in [ctl.applied_after(0.05)]
                   if c.supply_voltage_v == pytest.approx(10.0)]
    assert applied, "a 10 V command never took effect after the limit was raised to 60 V"
    graph.stop(proc)


@pytest.mark.ros
@pytest.mark.slow
def test_single_layout_recording_is_the_fixed_step_simulation(graph, tmp_path):
    """The single layout runs the core's fixed-step scheme with the in-process test sequence:
    recorded with --out (a passive recorder: the rig does not wait for it), it is
    simulate(method="fixed") at the same step, whatever the wall clock did."""
    import json

    from magbrake_sim import load_config, simulate

    out = tmp_path / "rt"
    proc = graph.rig("rig_rt", "--mode", "realtime", "--rate-factor", "2",
                     "--realtime-priority", "0", "--out", str(out))
    graph.wait(proc, 180.0)
    summary = json.loads((out / "summary.json").read_text())
    cfg = load_config().with_changes(**{"simulation.fixed_step_s": 1e-3})
    reference = simulate(cfg, method="fixed").summary  # the default model: flux_map
    assert summary["ticks"] == round(reference["sim_time_s"] / 1e-3) + 1
    assert summary["peak_current_A"] == pytest.approx(reference["peak_current_A"], rel=1e-9)
    assert summary["t_peak_current_s"] == pytest.approx(reference["t_peak_current_s"], abs=1e-9)
    assert [d["t_s"] for d in summary["detachments"]] == pytest.approx(
        [d["t_s"] for d in reference["detachments"]], abs=1e-9)
    assert len(summary["detachments"]) == 2 and summary["peak_current_A"] > 90.0
    assert summary["clock"]["mode"] == "realtime"


@pytest.mark.ros
@pytest.mark.slow
def test_the_launcher_names_a_node_that_died_and_exits_non_zero(graph, probe):
    from pathlib import Path

    from magbrake_sim.nodes.rig import EXIT_NODE_DIED, process_group

    proc = graph.rig("rig", "--model", "lumped", "--keep-running", "--duration", "600")
    ctl = _Controller(probe)
    ctl.wait_running()

    def em_solver_pid() -> int | None:
        for pid, _, _ in process_group(proc.pid):
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
            except OSError:
                continue
            if b"magbrake_sim.nodes.em_solver" in cmdline:
                return pid
        return None

    pid = em_solver_pid()
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    assert proc.wait(timeout=30) == EXIT_NODE_DIED
    assert "node em_solver exited (code -9)" in graph.log(proc)
    graph.stop(proc)


@pytest.mark.ros
@pytest.mark.slow
def test_ctrl_c_of_the_launcher_stops_the_single_layout_cleanly(graph, probe):
    from magbrake_sim.nodes.rig import EXIT_INTERRUPTED

    proc = graph.rig("rig", "--mode", "realtime", "--no-sequence", "--model", "lumped",
                     "--realtime-priority", "0")
    ctl = _Controller(probe)
    ctl.wait_running()
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    assert proc.wait(timeout=30) == EXIT_INTERRUPTED
    graph.stop(proc)  # fails if any process of the group is left
    log = graph.log(proc)
    assert "interrupted: disarmed, supply at 0 V" in log  # at warning level: --quiet shows it
    for bad in ("Traceback", "Aborted", "terminate called", "context is invalid"):
        assert bad not in log, log


@pytest.mark.ros
@pytest.mark.slow
def test_step_from_idle_publishes_tick_zero_runs_the_ticks_and_pauses(graph, probe):
    from magbrake_msgs.srv import Step

    proc = _start(graph, "autostart:=false")
    ctl = _Controller(probe)
    probe.spin_until(lambda: ctl.status is not None and
                     ctl.status.state == ctl.ClockStatus.STATE_IDLE and
                     ctl.pub.get_subscription_count() > 0, 90.0, "the rig idle")
    reply = ctl.call(Step, "/magbrake/clock/step", Step.Request(ticks=5))
    assert reply.success and reply.tick == 5, reply
    probe.spin_until(lambda: ctl.status.state == ctl.ClockStatus.STATE_PAUSED and
                     ctl.status.tick == 5, 30.0, "paused at tick 5")
    probe.spin_until(lambda: len(ctl.circuit) >= 6, 10.0, "six circuit states")
    assert [c.tick for c in ctl.circuit] == [0, 1, 2, 3, 4, 5]
    again = ctl.call(Step, "/magbrake/clock/step", Step.Request(ticks=2))
    assert again.success and again.tick == 7, again
    probe.spin_until(lambda: ctl.status.state == ctl.ClockStatus.STATE_PAUSED and
                     ctl.status.tick == 7, 30.0, "paused at tick 7")
    graph.stop(proc)


_FAULT_AFTER_START = """
import rclpy
from magbrake_sim.nodes.realtime_rig import STATE_FAULT, RealtimeRigNode
rclpy.init(args=["--ros-args", "-p", "model:=lumped", "-p", "autostart:=false"])
node = RealtimeRigNode()
node.trigger_configure()
node.trigger_activate()
assert node.start()
node.fault("a test fault")
print("in fault:", node.run_state == STATE_FAULT, "armed:", node.armed)
node.destroy_node()
rclpy.shutdown()
"""


def test_a_fault_after_the_start_is_logged_and_leaves_the_node_alive(graph):
    """The run state's log lines (info, then error for a fault) come from one method: the
    fault must be logged and the supply de-energised, not end in a ValueError of rclpy's
    logger (it refuses a second severity from one call site)."""
    proc = graph.start("fault_after_start", "-c", _FAULT_AFTER_START)
    graph.wait(proc, 120.0)
    log = graph.log(proc)
    assert "fault: a test fault" in log and "Traceback" not in log, log
    assert "in fault: True armed: False" in log, log
