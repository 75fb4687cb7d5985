"""Ctrl-C of the separate-process graph: SIGINT to every node's process group while the graph
ticks leaves every node exiting 0, with no abort and no traceback in its output, and no
process behind (conftest.Graph)."""
from __future__ import annotations

import os
import signal

import pytest

from graph_helpers import DEADLINE_S, EXIT_PROBLEMS, latest, params_file, start_nodes

pytestmark = pytest.mark.ros

EXIT_TIMEOUT_S = 20.0  # [s] a node must have exited this long after SIGINT
ROUNDS = 2  # SIGINT lands at a random point of the nodes' callbacks: more than one try


@pytest.mark.parametrize("round_", range(ROUNDS))
def test_sigint_stops_every_node_process_cleanly(graph, probe, tmp_path, round_):
    from magbrake_msgs.msg import ClockStatus
    from magbrake_sim.nodes.topics import CLOCK_STATUS

    status = latest(probe, ClockStatus, CLOCK_STATUS)
    # Long enough that the graph is busy ticking when the signal comes.
    procs = start_nodes(graph, params_file(tmp_path, "run.params.yaml",
                                           clock={"end_time_s": 100.0}))
    probe.spin_until(lambda: status["msg"] is not None and status["msg"].tick > 50,
                     DEADLINE_S * 2, "the separate-process graph ticking")
    for proc in procs.values():
        os.killpg(proc.pid, signal.SIGINT)
    codes = {}
    for name, proc in procs.items():
        try:
            codes[name] = proc.wait(timeout=EXIT_TIMEOUT_S)
        except Exception:
            codes[name] = None
    for name, proc in procs.items():
        log = graph.log(proc)
        assert codes[name] == 0, f"{name} exit code {codes[name]}:\n{log}"
        for problem in EXIT_PROBLEMS:
            assert problem not in log, f"{name} printed {problem!r}:\n{log}"
