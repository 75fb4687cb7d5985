"""Recording the lockstep rig graph: log time from /clock (``--use-sim-time``, and by default
with the rig's parameter file), and validation on the readings' header stamps, so a graph
recorded at wall time, however fast it ran, validates against its own model."""
from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from rosproc import in_process_node, spin_until

from rig_bridge.reader import open_bag
from rig_bridge.validation import validate

pytestmark = pytest.mark.ros
RECORDER_DRAIN_S = 2.0  # [s] for the recorders' queues after the graph exits
REPO = Path(__file__).resolve().parents[2]
PARAMS_FILE = REPO / "config" / "rig.params.yaml"
READINGS = "/magbrake/instruments/readings"
TICK_S = 1e-3  # the graph's tick (config/rig.params.yaml)
DURATION_S = 0.3  # [s] simulated: the first detachment (about 0.19 s) and its current peak
RUN_TIMEOUT_S = 400.0  # [s] wall-clock bound of the graph run on a loaded 2-core machine
LOOKAHEAD_TICKS = 16  # the clock's window of open ticks: /clock runs ahead of a reading by so many
START_TIMEOUT_S = 120.0  # [s] discovery on a loaded machine
RMSE_IN_NOISE = 3.0  # [1] ammeter RMSE over its noise sigma (quantisation included)


def _stamps(bag_path: Path) -> tuple[np.ndarray, np.ndarray, dict[str, str]]:
    """(log times, header stamps) [ns] of the readings, and the bag's custom_data."""
    with open_bag(bag_path) as bag:
        log, stamp = [], []
        for conn, t_ns, raw in bag.messages(topics=[READINGS]):
            msg = bag.deserialize(raw, conn.msgtype)
            log.append(t_ns)
            stamp.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        return np.array(log), np.array(stamp), bag.custom_data


def test_lockstep_graph_recorded_at_wall_time_validates_against_its_own_model(tmp_path, procs,
                                                                              domain_id):
    runs = tmp_path / "runs"  # does not exist: the recorder creates the parent folders
    wall = procs.start("wall", "-m", "magbrake_sim.cli", "bag", "record", "--out",
                       str(runs / "wall"))
    flag = procs.start("flag", "-m", "magbrake_sim.cli", "bag", "record", "--use-sim-time",
                       "--out", str(runs / "flag"))
    # the graph's own parameter file sets use_sim_time for every node: the recorder too
    graph_default = procs.start("graph_default", "-m", "rig_bridge.recorder", "--out",
                                str(runs / "params"), "--ros-args", "--params-file",
                                str(PARAMS_FILE))
    for proc, base in ((wall, "wall-clock"), (flag, "simulation"),
                       (graph_default, "simulation")):
        procs.wait_for_line(proc, f"log time: {base}", timeout_s=START_TIMEOUT_S)
    # The clock waits for its start service, so that no reading goes by before every recorder
    # subscribed (the machine may be slow to discover).
    params = tmp_path / "rig.params.yaml"
    params.write_text(PARAMS_FILE.read_text().replace("autostart: true", "autostart: false"))
    rig = procs.start("rig", "-m", "magbrake_sim.nodes.rig", "--quiet", "--params", str(params),
                      "--model", "magnetic_circuit", "--duration", str(DURATION_S))
    with in_process_node(domain_id, "starter") as (node, executor):
        spin_until(executor, lambda: node.count_subscribers(READINGS) >= 3
                   and node.count_publishers(READINGS) >= 1, timeout_s=START_TIMEOUT_S,
                   what="three recorders subscribed to the readings")
        for proc in (wall, flag, graph_default):
            procs.wait_for_line(proc, f"recording {READINGS}", timeout_s=START_TIMEOUT_S)
        from std_srvs.srv import Trigger

        client = node.create_client(Trigger, "/magbrake/clock/start")
        spin_until(executor, client.service_is_ready, timeout_s=START_TIMEOUT_S,
                   what="the clock's start service")
        spin_until(executor, client.call_async(Trigger.Request()).done, what="start")
    assert rig.wait(RUN_TIMEOUT_S) == 0, procs.log(rig)
    # The recorders are passive subscribers: on a loaded machine the graph's last readings can
    # still be in their queues when it exits (seen: 0.1 s of them), and SIGINT ends a recording
    # with what it has taken.
    time.sleep(RECORDER_DRAIN_S)
    for proc in (wall, flag, graph_default):
        assert procs.stop(proc, signal.SIGINT) == 0, procs.log(proc)

    log_wall, stamps, custom = _stamps(runs / "wall")
    assert custom["time_base"] == "receive_wall_time"
    # (the first readings may go by while the recorder still discovers the publishers: the
    # validation starts at the sequence's t = 0, from its latched status)
    assert stamps[-1] == pytest.approx(DURATION_S * 1e9, abs=TICK_S * 1e9)
    for name in ("flag", "params"):
        log_sim, stamps_sim, custom_sim = _stamps(runs / name)
        assert custom_sim["time_base"] == "sim_time", name
        # /clock at receipt: the reading's own tick, or the clock's open window later (more
        # for readings queued while the recorder was busy discovering: a burst at the start)
        lag = log_sim - stamps_sim
        assert lag.min() >= 0, name
        assert np.median(lag) <= (LOOKAHEAD_TICKS + 1) * TICK_S * 1e9, name
        assert log_sim[-1] - stamps_sim[-1] <= (LOOKAHEAD_TICKS + 1) * TICK_S * 1e9, name

    # The graph's scheme (fixed steps of one tick) and instruments (rig_sensors' parameters).
    config = tmp_path / "graph.yaml"
    config.write_text(f"simulation:\n  method: fixed\n  fixed_step_s: {TICK_S}\n")
    metrics = validate(runs / "wall", ["magnetic_circuit"], tmp_path / "validation",
                       config=config, instruments=PARAMS_FILE, plots=False)
    assert metrics["time_base"] == "header stamps"
    assert metrics["drive"] == "sequence"
    assert metrics["pull_start"]["source"] == "sequence status topic"
    cur = metrics["models"]["magnetic_circuit"]["channels"]["ammeter_current"]
    sigma_A = 0.01  # [A] rig_sensors' ammeter noise (config/rig.params.yaml)
    assert cur["rmse"] < RMSE_IN_NOISE * sigma_A, cur
    assert cur["correlation"] > 0.99
    assert len(metrics["measured_detachments_s"]) == 1
    det = metrics["models"]["magnetic_circuit"]["detachments"][0]
    assert abs(det["current"]["peak_time_error_s"]) <= TICK_S
