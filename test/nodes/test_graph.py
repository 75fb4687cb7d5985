"""The rig graph over DDS: lockstep against the in-process simulator, determinism, real-time
pacing, the example controller in the loop, command validation, the watchdog, clean Ctrl-C.

Every test runs on a ROS domain of its own with discovery limited to localhost, waits with
deadlines (never fixed sleeps for discovery) and stops its processes with SIGINT to their
process group, checking that none is left (conftest.Graph).
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from graph_helpers import diagnostics as watch_diagnostics
from graph_helpers import latest

pytestmark = pytest.mark.ros

TICK_S = 1e-3  # the graph's default tick (config/rig.params.yaml)
SHORT_RUN_S = 0.3  # covers the first detachment (about 0.2 s) and its current peak
RUN_TIMEOUT_S = 400.0  # [s] wall-clock bound of one graph run on a loaded 2-core machine
REL_TOL = 0.01  # issue 3: peak current and detachment force within 1 %
PACING_TOLERANCE = 0.10  # real time at rate factor 1: achieved rate within 10 %
SETPOINT_TOL = 0.01  # the example controller holds the set-point within 1 %
DEADLINE_S = 60.0  # [s] deadline for discovery and for a graph to react
# The default rig's model (flux_map) makes the fixed-step scheme's current peak lag the stiff
# one by a few steps (test/core/test_rig_dynamics.py FIXED_STEP_CASES); measured for the
# default 10-pad rig at the 50 µs tick: 1.3e-4 s (2.6 steps). The graph reproduces the
# fixed-step simulator exactly, so it lags alike.
PEAK_LAG_S = 2.5e-4


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def _timeseries(out: Path) -> np.ndarray:
    return np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)


@pytest.mark.slow
def test_lockstep_graph_matches_the_in_process_simulator_and_repeats_exactly(graph, tmp_path):
    from magbrake_sim.config import load_config
    from magbrake_sim.simulate import simulate

    # "again": one tick at a time instead of the clock's window of open ticks (lookahead).
    runs = {"processes": [], "one_process": ["--one-process"],
            "again": ["--one-process", "--lookahead", "1"]}
    for name, extra in runs.items():
        proc = graph.rig(name, "--duration", str(SHORT_RUN_S), "--out", str(tmp_path / name),
                         "--no-plot", *extra)
        graph.wait(proc, RUN_TIMEOUT_S)
    graph_summary = _summary(tmp_path / "processes")

    cfg = load_config().with_changes(**{"simulation.fixed_step_s": TICK_S})
    reference = simulate(cfg, duration_s=SHORT_RUN_S, method="fixed").summary
    assert graph_summary["tick_s"] == TICK_S
    assert graph_summary["peak_current_A"] == pytest.approx(reference["peak_current_A"],
                                                            rel=REL_TOL)
    assert abs(graph_summary["t_peak_current_s"] - reference["t_peak_current_s"]) <= 2 * TICK_S
    assert graph_summary["detachments"], "no detachment in the graph run"
    assert graph_summary["detachments"][0]["load_cell_N"] == pytest.approx(
        reference["detachments"][0]["load_cell_N"], rel=REL_TOL)
    # The same summary.json: every key of the in-process one but the integrator's statistics,
    # the same parameters, and the energy balance of the same scheme (same formulas, from the
    # nodes' messages: equal to rounding).
    assert set(reference) - set(graph_summary) == {"integrator"}
    assert graph_summary["parameters"] == reference["parameters"]
    assert graph_summary["model_parameters"]["model"] == reference["model_parameters"]["model"]
    for key, value in reference["energy_balance"].items():
        if key not in ("residual_J", "relative_residual"):
            assert graph_summary["energy_balance"][key] == pytest.approx(value, rel=1e-9), key
    assert abs(graph_summary["energy_balance"]["residual_J"] -
               reference["energy_balance"]["residual_J"]) <= 1e-9 * reference[
        "energy_balance"]["supply_J"]

    # Deterministic: the same numbers whether the nodes share a process or not, run after run.
    first = _timeseries(tmp_path / "processes")
    for name in ("one_process", "again"):
        other = _timeseries(tmp_path / name)
        assert other.dtype.names == first.dtype.names
        for column in first.dtype.names:
            np.testing.assert_array_equal(other[column], first[column], err_msg=column)
        assert _summary(tmp_path / name)["peak_current_A"] == graph_summary["peak_current_A"]


@pytest.mark.slow
def test_graph_converges_to_the_stiff_in_process_simulator_as_the_tick_shrinks(graph, tmp_path):
    """At the core's fixed step (simulation.fixed_step_s, 50 µs) the graph meets the issue's
    criteria against the default (stiff, adaptive) in-process simulator (the peak's time within
    PEAK_LAG_S, the scheme's lag with the default model); at the 1 ms real-time tick the
    partitioned scheme's first-order error shows in the sharp detachment peak (docs/nodes.md),
    which is why the test above compares at equal steps."""
    from magbrake_sim.config import load_config
    from magbrake_sim.simulate import simulate

    cfg = load_config()
    tick = cfg.simulation.fixed_step_s
    proc = graph.rig("fine", "--one-process", "--dt", repr(tick), "--duration", str(SHORT_RUN_S),
                     "--out", str(tmp_path / "fine"), "--no-plot")
    graph.wait(proc, RUN_TIMEOUT_S)
    fine = _summary(tmp_path / "fine")
    # The in-process simulator's stiff adaptive method (PEAK_LAG_S was measured against it).
    reference = simulate(cfg, duration_s=SHORT_RUN_S, method="stiff").summary
    assert reference["method"] == "stiff"
    assert fine["peak_current_A"] == pytest.approx(reference["peak_current_A"], rel=REL_TOL)
    assert abs(fine["t_peak_current_s"] - reference["t_peak_current_s"]) <= max(2 * tick,
                                                                              PEAK_LAG_S)
    assert fine["detachments"][0]["load_cell_N"] == pytest.approx(
        reference["detachments"][0]["load_cell_N"], rel=REL_TOL)


@pytest.mark.slow
def test_real_time_mode_paces_at_the_rate_factor(graph, tmp_path):
    dt, duration = 0.02, 2.0  # 50 Hz: well within what a loaded 2-core machine sustains
    proc = graph.rig("realtime", "--one-process", "--layout", "graph", "--mode", "realtime",
                     "--rate-factor", "1.0",
                     "--dt", str(dt), "--duration", str(duration), "--out", str(tmp_path / "rt"),
                     "--no-plot")
    graph.wait(proc, RUN_TIMEOUT_S)
    clock = _summary(tmp_path / "rt")["clock"]
    assert clock["mode"] == "realtime"
    assert clock["achieved_rate_factor"] == pytest.approx(1.0, abs=PACING_TOLERANCE), clock
    # The latency statistics are reported (how low they are is a benchmark's figure, not a
    # test's: benchmarks/bench_nodes.py).
    assert 0.0 < clock["latency_p50_s"] <= clock["latency_p99_s"], clock


@pytest.mark.slow
def test_the_graph_in_one_process_runs_late_at_1_khz_instead_of_stalling(graph, tmp_path):
    """1 kHz is beyond the graph in one process here: under the events executor it must run
    late to the end, not stall (a stalled run is faulted after participant_timeout_s, exit 2;
    a pace timer reset at every tick stalled it after a few dozen ticks)."""
    proc = graph.rig("rt1k", "--one-process", "--layout", "graph", "--mode", "realtime",
                     "--executor", "events", "--rate-factor", "1.0", "--dt", "0.001",
                     "--duration", "0.3", "--out", str(tmp_path / "rt1k"), "--no-plot")
    graph.wait(proc, RUN_TIMEOUT_S)
    clock = _summary(tmp_path / "rt1k")["clock"]
    assert clock["mode"] == "realtime" and clock["ticks"] >= 300, clock
    assert 0.0 < clock["achieved_rate_factor"] <= 1.0 + PACING_TOLERANCE, clock


def _t(msg) -> float:
    return msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec


@pytest.mark.slow
def test_example_controller_holds_its_current_set_point(graph, tmp_path):
    setpoint_a, duration_s = 30.0, 1.5
    # A node's own section of a parameter file wins over -p: override in a second file.
    override = tmp_path / "controller.params.yaml"
    override.write_text(f"current_controller:\n  ros__parameters:\n    setpoint_a: {setpoint_a}\n")
    graph.start("controller", "-m", "magbrake_sim.nodes.controller", "--ros-args",
                "--params-file", str(Path(__file__).resolve().parents[2] / "config" /
                                     "rig.params.yaml"),
                "--params-file", str(override), "--log-level", "warn")
    # The recorder (a lockstep participant) keeps every tick; the controller is external.
    rig = graph.rig("rig", "--one-process", "--no-sequence", "--dt", "0.002",
                    "--duration", str(duration_s), "--out", str(tmp_path / "run"), "--no-plot")
    graph.wait(rig, RUN_TIMEOUT_S)
    ts = _timeseries(tmp_path / "run")
    late = ts["ammeter_current_A"][ts["t_s"] >= 1.0]
    assert late.size > 50
    assert np.mean(late) == pytest.approx(setpoint_a, rel=SETPOINT_TOL)
    assert np.max(np.abs(late - setpoint_a)) < 0.05 * setpoint_a


@pytest.mark.slow
def test_bad_commands_are_rejected_counted_and_the_last_valid_one_held(graph, probe):
    from magbrake_msgs.msg import ActuatorCommand, CircuitState, SupplyCommand
    from magbrake_sim.nodes.qos import qos_of
    from magbrake_sim.nodes.topics import ACTUATOR_COMMAND, CIRCUIT_STATE, SUPPLY_COMMAND

    circuit = latest(probe, CircuitState, CIRCUIT_STATE)
    diagnostics = watch_diagnostics(probe)
    supply_pub = probe.create_publisher(SupplyCommand, SUPPLY_COMMAND.name,
                                        qos_of(SUPPLY_COMMAND))
    actuator_pub = probe.create_publisher(ActuatorCommand, ACTUATOR_COMMAND.name,
                                          qos_of(ACTUATOR_COMMAND))
    graph.rig("rig", "--one-process", "--no-sequence", "--duration", "100")
    probe.spin_until(lambda: circuit["msg"] is not None and circuit["msg"].tick > 700 and
                     supply_pub.get_subscription_count() > 0 and
                     actuator_pub.get_subscription_count() > 0, DEADLINE_S * 3,
                     "the graph past t = 0.7 s, matched to our publishers")

    def now_ns():
        s = circuit["msg"].header.stamp
        return s.sec * 1_000_000_000 + s.nanosec

    def supply(value, stamp_ns, frame=""):
        msg = SupplyCommand(supply_voltage_v=value)
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        supply_pub.publish(msg)

    def actuator(values, frame, stamp_ns):
        msg = ActuatorCommand(force_n=[float(v) for v in values])
        msg.header.frame_id = frame
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        actuator_pub.publish(msg)

    supply(9.0, now_ns(), "rail")  # the frame empty or the rail's: both accepted
    supply(10.0, now_ns())
    probe.spin_until(lambda: diagnostics.get("supply_circuit", {}).get(
        "supply_voltage_accepted", "0") == "2", DEADLINE_S, "two valid commands accepted")
    t = now_ns()
    for value, stamp in ((math.nan, t), (math.inf, t), (-math.inf, t), (1e6, t),
                         (5.0, t - 600_000_000), (5.0, t + 10_000_000_000)):
        supply(value, stamp)
    supply(5.0, t, "base_link")
    actuator([0.0] * 10, "world", t)
    actuator([0.0] * 3, "rail", t)
    actuator([math.nan] + [0.0] * 9, "rail", t)
    actuator([1e9] + [0.0] * 9, "rail", t)
    expected_supply = {"non_finite": 3, "out_of_range": 1, "stale": 1, "future": 1,
                       "wrong_frame": 1}
    expected_actuator = {"wrong_frame": 1, "wrong_length": 1, "non_finite": 1,
                         "out_of_range": 1}

    def counted() -> bool:
        s = diagnostics.get("supply_circuit", {})
        a = diagnostics.get("pad_dynamics", {})
        return all(int(s.get(f"supply_voltage_rejected_{k}", 0)) >= n
                   for k, n in expected_supply.items()) and \
            all(int(a.get(f"actuator_force_rejected_{k}", 0)) >= n
                for k, n in expected_actuator.items())
    probe.spin_until(counted, DEADLINE_S, f"rejections counted: {expected_supply}, "
                     f"{expected_actuator}")
    assert int(diagnostics["supply_circuit"]["supply_voltage_rejected"]) == 7
    assert int(diagnostics["pad_dynamics"]["actuator_force_rejected"]) == 4
    tick = circuit["msg"].tick
    probe.spin_until(lambda: circuit["msg"].tick > tick + 5, DEADLINE_S, "more ticks")
    assert circuit["msg"].supply_voltage_v == pytest.approx(10.0)  # the last valid one, held


@pytest.mark.slow
def test_watchdog_puts_the_supply_into_the_safe_state_when_commands_stop(graph, probe):
    from magbrake_msgs.msg import CircuitState, SupplyCommand
    from magbrake_sim.nodes.qos import qos_of
    from magbrake_sim.nodes.topics import CIRCUIT_STATE, SUPPLY_COMMAND

    circuit = latest(probe, CircuitState, CIRCUIT_STATE)
    diagnostics = watch_diagnostics(probe)
    pub = probe.create_publisher(SupplyCommand, SUPPLY_COMMAND.name, qos_of(SUPPLY_COMMAND))
    graph.rig("rig", "--one-process", "--layout", "graph", "--no-sequence", "--mode", "realtime",
              "--dt", "0.005",
              "--duration", "100")
    probe.spin_until(lambda: circuit["msg"] is not None and pub.get_subscription_count() > 0,
                     DEADLINE_S, "the real-time graph running")

    def send() -> None:
        msg = SupplyCommand(supply_voltage_v=12.0)
        msg.header.stamp = circuit["msg"].header.stamp
        pub.publish(msg)

    end = time.monotonic() + 1.5  # valid commands at about 50 Hz, then silence
    while time.monotonic() < end:
        send()
        t0 = time.monotonic()
        probe.spin_until(lambda t0=t0: time.monotonic() - t0 >= 0.02, 1.0, "20 ms")
    assert circuit["msg"].supply_voltage_v == pytest.approx(12.0)  # not tripped while fed
    probe.spin_until(lambda: diagnostics.get("supply_circuit", {}).get("watchdog_tripped")
                     == "True", DEADLINE_S, "the watchdog to trip")
    probe.spin_until(lambda: circuit["msg"].supply_voltage_v == 0.0, DEADLINE_S,
                     "the supply at the safe voltage")
    # At least this trip (one more may come from the start, before our first command).
    assert int(diagnostics["supply_circuit"]["watchdog_trips"]) >= 1


def test_ctrl_c_stops_every_node_process(graph, probe):
    from magbrake_msgs.msg import ClockStatus
    from magbrake_sim.nodes.topics import CLOCK_STATUS

    status = latest(probe, ClockStatus, CLOCK_STATUS)
    rig = graph.rig("rig", "--duration", "100")
    probe.spin_until(lambda: status["msg"] is not None and status["msg"].tick > 2, DEADLINE_S * 3,
                     "the multi-process graph ticking")
    graph.stop(rig)  # SIGINT to the group; fails if any process is left


@pytest.mark.slow
def test_lifecycle_disarms_and_re_arms_the_supply(graph, probe):
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState, GetState

    from magbrake_msgs.msg import CircuitState, SupplyCommand
    from magbrake_sim.nodes.qos import qos_of
    from magbrake_sim.nodes.topics import CIRCUIT_STATE, SUPPLY_COMMAND

    circuit = latest(probe, CircuitState, CIRCUIT_STATE)
    pub = probe.create_publisher(SupplyCommand, SUPPLY_COMMAND.name, qos_of(SUPPLY_COMMAND))
    change = probe.create_client(ChangeState, "/supply_circuit/change_state")
    get = probe.create_client(GetState, "/supply_circuit/get_state")
    graph.rig("rig", "--one-process", "--no-sequence", "--duration", "100")
    probe.spin_until(lambda: circuit["msg"] is not None and pub.get_subscription_count() > 0
                     and change.service_is_ready() and get.service_is_ready(), DEADLINE_S * 3,
                     "the graph and the lifecycle services")

    def call(client, request):
        future = client.call_async(request)
        probe.spin_until(future.done, DEADLINE_S, "a lifecycle service reply")
        return future.result()

    def settle(voltage: float, what: str) -> None:
        probe.spin_until(lambda: circuit["msg"].supply_voltage_v == pytest.approx(voltage),
                         DEADLINE_S, what)

    assert call(get, GetState.Request()).current_state.label == "active"
    msg = SupplyCommand(supply_voltage_v=10.0)
    msg.header.stamp = circuit["msg"].header.stamp
    pub.publish(msg)
    settle(10.0, "the supply at the commanded 10 V")
    assert call(change, ChangeState.Request(
        transition=Transition(id=Transition.TRANSITION_DEACTIVATE))).success
    settle(0.0, "the disarmed supply at the safe 0 V")
    assert call(change, ChangeState.Request(
        transition=Transition(id=Transition.TRANSITION_ACTIVATE))).success
    settle(10.0, "the re-armed supply back at the held 10 V")


@pytest.mark.slow
def test_pause_step_and_resume_with_a_window_of_open_ticks(graph, probe):
    """Lockstep with the default lookahead: pause stops at the end of the open window, step n
    runs exactly n more ticks (the participants compute no tick beyond), resume continues."""
    from std_srvs.srv import Trigger

    from magbrake_msgs.msg import CircuitState, ClockStatus
    from magbrake_msgs.srv import Step
    from magbrake_sim.nodes.topics import (
        CIRCUIT_STATE,
        CLOCK_STATUS,
        SRV_PAUSE,
        SRV_RESUME,
        SRV_STEP,
    )

    status = latest(probe, ClockStatus, CLOCK_STATUS)
    circuit = latest(probe, CircuitState, CIRCUIT_STATE)
    pause = probe.create_client(Trigger, SRV_PAUSE[0])
    resume = probe.create_client(Trigger, SRV_RESUME[0])
    step = probe.create_client(Step, SRV_STEP[0])
    # --keep-running: one process finishes the 1.7 s sequence in under 2 s of wall time, and
    # the test must not race the end of the run.
    graph.rig("rig", "--one-process", "--duration", "100", "--keep-running")
    probe.spin_until(lambda: status["msg"] is not None and status["msg"].tick > 50 and
                     pause.service_is_ready() and step.service_is_ready() and
                     resume.service_is_ready(), DEADLINE_S * 3, "the graph ticking")

    def call(client, request):
        future = client.call_async(request)
        probe.spin_until(future.done, DEADLINE_S, "a clock service reply")
        return future.result()

    def settled(tick=None):
        msg = status["msg"]
        return msg.state == ClockStatus.STATE_PAUSED and not msg.waiting_for and \
            circuit["msg"] is not None and circuit["msg"].tick == msg.tick and \
            (tick is None or msg.tick == tick)

    assert call(pause, Trigger.Request()).success
    probe.spin_until(settled, DEADLINE_S, "the paused clock with every open tick done")
    paused = status["msg"].tick
    reply = call(step, Step.Request(ticks=5))
    assert reply.success and reply.tick == paused + 5
    probe.spin_until(lambda: settled(paused + 5), DEADLINE_S, "five ticks stepped")
    assert max(m.tick for m in circuit["all"]) == paused + 5  # nothing computed beyond
    assert call(resume, Trigger.Request()).success
    probe.spin_until(lambda: status["msg"].state == ClockStatus.STATE_RUNNING and
                     circuit["msg"].tick > paused + 50, DEADLINE_S, "the resumed graph")


@pytest.mark.slow
def test_lockstep_runs_on_after_the_sequence_when_stop_when_finished_is_off(graph, rig_config,
                                                                            tmp_path):
    """``stop_when_finished: false``: the clock keeps opening ticks after the test sequence
    reported it finished, up to end_time_s (it used to stop opening them at the finishing
    tick while staying RUNNING, so the run never ended)."""
    # One detachment: the sequence finishes at 0.906 s of simulated time (1 ms tick).
    config = rig_config(**{"sequence.detachments": 1})
    duration_s = 1.2
    proc = graph.rig("on", "--one-process", "--keep-running", "--config",
                     str(config), "--duration", str(duration_s), "--out", str(tmp_path / "on"),
                     "--no-plot")
    graph.wait(proc, RUN_TIMEOUT_S)
    summary = _summary(tmp_path / "on")
    assert summary["detachments"], "the sequence did not run"
    assert summary["clock"]["ticks"] == round(duration_s / TICK_S) + 1


_EARLY_COMMANDS = """
import rclpy
from magbrake_msgs.msg import ActuatorCommand, SupplyCommand, Tick
from magbrake_sim.config import load_config
from magbrake_sim.nodes.recorder import RecorderNode
rclpy.init()
node = RecorderNode(load_config(), commands_from_sequence=True, method="fixed")
node._command("supply", SupplyCommand(supply_voltage_v=24.0))  # stamp 0: tick 0
node._command("actuator", ActuatorCommand())
node._on_tick(Tick(tick=0, dt_s=0.001))
print("filed:", node.has("supply", 0), node.has("actuator", 0))
node.destroy_node()
rclpy.shutdown()
"""


def test_the_recorder_files_commands_that_came_before_the_first_tick(graph):
    """Delivery order between topics is free: a tick-0 command before the first Tick must be
    kept for tick 0 (dropped, the recorder would wait at tick -1 for good)."""
    proc = graph.start("early_commands", "-c", _EARLY_COMMANDS)
    graph.wait(proc, 120.0)
    assert "filed: True True" in graph.log(proc), graph.log(proc)
