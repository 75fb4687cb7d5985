"""Safe states that hold, limits in force when set, faults named: the supply de-energised on
every lifecycle transition out of active (and for good once finalized), command limits set at
run time bounding the next command, a killed participant named by the clock and the run
faulted within the participant timeout, the supply de-energised on that fault, diagnostics
levels that recover.

Commands are sent as an external controller would (``--no-sequence``: latest mode), stamped
with the newest circuit state's stamp or not at all (zero: "now, as received").
"""
from __future__ import annotations

import os
import signal
import time

import pytest

from graph_helpers import (
    DEADLINE_S,
    change_state,
    diagnostics,
    latest,
    lifecycle_state,
    params_file,
    set_parameter,
    start_nodes,
)

pytestmark = pytest.mark.ros

SETTLE_TICKS = 20  # ticks a held value is watched for


class _Rig:
    """A one-process rig without the test sequence, and the probe's view of it."""

    def __init__(self, graph, probe) -> None:
        from rclpy.qos import QoSProfile

        from magbrake_msgs.msg import (
            ActuatorCommand,
            CircuitState,
            InstrumentReadings,
            SupplyCommand,
        )
        from magbrake_sim.nodes.qos import qos_of
        from magbrake_sim.nodes.topics import (
            ACTUATOR_COMMAND,
            CIRCUIT_STATE,
            INSTRUMENT_READINGS,
            SUPPLY_COMMAND,
        )

        self.probe = probe
        self.circuit = latest(probe, CircuitState, CIRCUIT_STATE)
        # As a ROS user subscribes by default: reliable, keep last 10.
        self.readings = latest(probe, InstrumentReadings, INSTRUMENT_READINGS,
                               qos=QoSProfile(depth=10))
        self.diagnostics = diagnostics(probe)
        self.supply_pub = probe.create_publisher(SupplyCommand, SUPPLY_COMMAND.name,
                                                 qos_of(SUPPLY_COMMAND))
        self.actuator_pub = probe.create_publisher(ActuatorCommand, ACTUATOR_COMMAND.name,
                                                   qos_of(ACTUATOR_COMMAND))
        self.SupplyCommand, self.ActuatorCommand = SupplyCommand, ActuatorCommand
        graph.rig("rig", "--one-process", "--no-sequence", "--duration", "100")
        probe.spin_until(lambda: self.circuit["msg"] is not None and
                         self.supply_pub.get_subscription_count() > 0 and
                         self.actuator_pub.get_subscription_count() > 0 and
                         "supply_circuit" in self.diagnostics, DEADLINE_S * 3,
                         "the graph ticking, matched to our publishers")

    def supply(self, volts: float, stamped: bool = True, frame: str = "") -> int:
        """Send a supply command; returns its stamp [ns]."""
        msg = self.SupplyCommand(supply_voltage_v=float(volts))
        msg.header.frame_id = frame
        if stamped:
            msg.header.stamp = self.circuit["msg"].header.stamp
        self.supply_pub.publish(msg)
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def actuator(self, newtons: list[float]) -> None:
        msg = self.ActuatorCommand(force_n=[float(f) for f in newtons])
        msg.header.frame_id = "rail"
        msg.header.stamp = self.circuit["msg"].header.stamp
        self.actuator_pub.publish(msg)

    def settle(self, volts: float, what: str) -> None:
        self.probe.spin_until(
            lambda: self.circuit["msg"].supply_voltage_v == pytest.approx(volts, abs=1e-9),
            DEADLINE_S, what)

    def holds(self, volts: float) -> None:
        """The supply stays at ``volts`` for SETTLE_TICKS more ticks."""
        tick = self.circuit["msg"].tick
        seen = []

        def more() -> bool:
            seen.append(self.circuit["msg"].supply_voltage_v)
            return self.circuit["msg"].tick > tick + SETTLE_TICKS
        self.probe.spin_until(more, DEADLINE_S, f"{SETTLE_TICKS} more ticks")
        assert self.circuit["msg"].supply_voltage_v == pytest.approx(volts, abs=1e-9), seen[-5:]

    def supply_diagnostics(self, condition, what: str) -> dict:
        self.probe.spin_until(lambda: condition(self.diagnostics.get("supply_circuit", {})),
                              DEADLINE_S, what)
        return self.diagnostics["supply_circuit"]


@pytest.mark.slow
def test_every_lifecycle_transition_out_of_active_de_energises_the_supply(graph, probe):
    from lifecycle_msgs.msg import Transition

    rig = _Rig(graph, probe)
    probe.spin_until(lambda: rig.readings["msg"] is not None, DEADLINE_S,
                     "the readings at a default-QoS (reliable) subscriber")
    node = "supply_circuit"
    rig.supply(10.0)
    rig.settle(10.0, "the supply at the commanded 10 V")

    assert change_state(probe, node, Transition.TRANSITION_DEACTIVATE)
    rig.settle(0.0, "the deactivated supply at the safe 0 V")
    status = rig.supply_diagnostics(lambda d: d.get("armed") == "False",
                                    "diagnostics saying disarmed")
    assert status["level"] >= 1 and "deactivated" in status["message"], status

    # Cleanup: unconfigured, and the command in force is forgotten.
    assert change_state(probe, node, Transition.TRANSITION_CLEANUP)
    assert lifecycle_state(probe, node) == "unconfigured"
    rig.holds(0.0)
    status = rig.supply_diagnostics(lambda d: "cleaned up" in d.get("message", ""),
                                    "diagnostics saying cleaned up")
    assert status["level"] >= 1, status
    assert change_state(probe, node, Transition.TRANSITION_CONFIGURE)
    assert change_state(probe, node, Transition.TRANSITION_ACTIVATE)
    rig.holds(0.0)  # armed again, from the safe value: the 10 V before cleanup is gone

    # Shutdown straight from active: finalized, de-energised, and it stays so.
    rig.supply(10.0, stamped=False)  # a zero stamp: "now, as received"
    rig.settle(10.0, "the re-armed supply at an unstamped 10 V command")
    assert change_state(probe, node, Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert lifecycle_state(probe, node) == "finalized"
    rig.settle(0.0, "the finalized supply at the safe 0 V")
    status = rig.supply_diagnostics(lambda d: d.get("level") == 2,
                                    "diagnostics at ERROR for the finalized supply")
    assert status["armed"] == "False" and "shut down" in status["message"], status
    assert not change_state(probe, node, Transition.TRANSITION_ACTIVATE)
    rig.supply(12.0)
    rig.holds(0.0)


@pytest.mark.slow
def test_limits_set_at_run_time_bound_the_next_command(graph, probe):
    rig = _Rig(graph, probe)
    rig.supply(10.0)
    rig.settle(10.0, "the supply at the commanded 10 V")

    assert set_parameter(probe, "supply_circuit", "max_supply_voltage_v", 30.0).successful
    rig.supply(35.0)
    rig.supply_diagnostics(lambda d: int(d.get("supply_voltage_rejected_out_of_range", 0)) >= 1,
                           "35 V rejected against the new 30 V limit")
    rig.holds(10.0)  # the last valid command, held
    sent_ns = rig.supply(25.0)
    rig.settle(25.0, "25 V, within the new limit, applied")
    echoed = rig.circuit["msg"].command_stamp  # the command in force, by its stamp
    assert echoed.sec * 1_000_000_000 + echoed.nanosec == sent_ns

    # A command in force that new limits exclude gives way to the safe value (set at run time).
    assert set_parameter(probe, "supply_circuit", "safe_supply_voltage_v", 1.0).successful
    assert set_parameter(probe, "supply_circuit", "max_supply_voltage_v", 8.0).successful
    rig.settle(1.0, "the safe 1 V instead of the 25 V now out of range")
    refused = set_parameter(probe, "supply_circuit", "min_supply_voltage_v", 2.0)
    assert not refused.successful and "safe_supply_voltage_v" in refused.reason
    assert set_parameter(probe, "supply_circuit", "min_supply_voltage_v", 0.5).successful
    rig.supply(0.2)
    rig.supply_diagnostics(lambda d: int(d.get("supply_voltage_rejected_out_of_range", 0)) >= 2,
                           "0.2 V rejected against the new 0.5 V lower limit")
    rig.holds(1.0)

    # The actuator limit of the pad dynamics alike.
    assert set_parameter(probe, "pad_dynamics", "max_actuator_force_n", 100.0).successful
    pads = 10
    rig.actuator([200.0] * pads)
    rig.actuator([-150.0] * pads)
    rig.actuator([50.0] * pads)
    probe.spin_until(lambda: int(rig.diagnostics.get("pad_dynamics", {}).get(
        "actuator_force_rejected_out_of_range", 0)) == 2 and int(rig.diagnostics[
            "pad_dynamics"].get("actuator_force_accepted", 0)) >= 1, DEADLINE_S,
        "200 N and -150 N rejected against the new 100 N limit, 50 N accepted")

    # Diagnostics recover: WARN while commands were rejected in the last period, OK after,
    # the counts kept.
    status = rig.supply_diagnostics(lambda d: d.get("level") == 0,
                                    "the supply's diagnostics back to OK")
    assert int(status["supply_voltage_rejected"]) >= 2 and 1 in status["levels"], status


@pytest.mark.slow
def test_a_killed_participant_is_named_and_the_run_faults_in_its_safe_state(graph, probe,
                                                                              tmp_path):
    from magbrake_msgs.msg import ClockStatus
    from magbrake_sim.nodes.topics import CLOCK_STATUS

    timeout_s = 4.0
    status = latest(probe, ClockStatus, CLOCK_STATUS)
    diag = diagnostics(probe)
    procs = start_nodes(graph, params_file(tmp_path, "run.params.yaml", clock={
        "end_time_s": 100.0, "participant_timeout_s": timeout_s}))
    probe.spin_until(lambda: status["msg"] is not None and status["msg"].tick > 100,
                     DEADLINE_S * 2, "the separate-process graph ticking")
    os.killpg(procs["em_solver"].pid, signal.SIGKILL)
    killed = time.monotonic()
    probe.spin_until(lambda: status["msg"].state == ClockStatus.STATE_FAULT,
                     timeout_s + DEADLINE_S / 2, "the clock's fault")
    faulted_after_s = time.monotonic() - killed
    fault = status["msg"].fault
    assert "em_solver" in fault and "not answering" in fault, fault
    for alive in ("supply_circuit", "pad_dynamics", "rig_sensors", "test_sequence"):
        assert alive not in fault, fault
    assert faulted_after_s >= timeout_s - 0.5, faulted_after_s
    # Named on /diagnostics while it was silent, and the fault at ERROR.
    probe.spin_until(lambda: diag.get("clock", {}).get("level") == 2, DEADLINE_S,
                     "the clock's diagnostics at ERROR")
    assert "em_solver" in diag["clock"]["fault"]
    clock_log = graph.log(procs["clock"])
    named = [line for line in clock_log.splitlines() if "not answering" in line]
    assert named and all("em_solver not answering" in line for line in named), clock_log
    assert not any(f"{alive} not answering" in line for line in named
                   for alive in ("supply_circuit", "pad_dynamics", "rig_sensors",
                                 "test_sequence")), clock_log
    # The supply de-energised on the fault, and says so.
    probe.spin_until(lambda: diag.get("supply_circuit", {}).get("clock_fault"), DEADLINE_S,
                     "the supply circuit's diagnostics on the fault")
    supply = diag["supply_circuit"]
    assert supply["armed"] == "False" and supply["level"] == 2, supply
    assert "de-energised" in graph.log(procs["supply_circuit"])
    # One time base: the clock stamps /diagnostics in simulation time, wall time as a value.
    stamp_s = diag["clock"]["stamp_ns"] * 1e-9
    assert stamp_s == pytest.approx(status["msg"].tick * status["msg"].dt_s, abs=0.5)
    assert float(diag["clock"]["wall_time_s"]) > 1e9


@pytest.mark.slow
def test_a_restarted_participant_cannot_rejoin_and_faults_the_run_at_once(graph, probe,
                                                                           tmp_path):
    """A participant restarted during a run starts again at tick 0 (its state is gone): the
    clock says so and faults the run at once instead of waiting for the timeout, and the
    restarted supply circuit goes to its safe state on the fault."""
    from magbrake_msgs.msg import ClockStatus
    from magbrake_sim.nodes.topics import CLOCK_STATUS

    timeout_s = 60.0  # far beyond the test: the fault must come from the restart
    status = latest(probe, ClockStatus, CLOCK_STATUS)
    diag = diagnostics(probe)
    run = params_file(tmp_path, "run.params.yaml", clock={
        "end_time_s": 100.0, "participant_timeout_s": timeout_s})
    procs = start_nodes(graph, run)
    probe.spin_until(lambda: status["msg"] is not None and status["msg"].tick > 100,
                     DEADLINE_S * 2, "the separate-process graph ticking")
    os.killpg(procs["supply_circuit"].pid, signal.SIGKILL)
    procs["supply_circuit"].wait()
    restarted = start_nodes(graph, run, names=["supply_circuit"])["supply_circuit"]
    started = time.monotonic()
    probe.spin_until(lambda: status["msg"].state == ClockStatus.STATE_FAULT, DEADLINE_S,
                     "the clock's fault")
    assert time.monotonic() - started < timeout_s
    assert "supply_circuit restarted" in status["msg"].fault, status["msg"].fault
    probe.spin_until(lambda: diag.get("supply_circuit", {}).get("clock_fault") and
                     diag["supply_circuit"]["armed"] == "False", DEADLINE_S,
                     "the restarted supply circuit de-energised on the fault")
    assert "de-energised" in graph.log(restarted)
