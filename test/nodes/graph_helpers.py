"""Probes of the rig-graph tests: newest messages, /diagnostics per node, the separate-process
graph started node by node (each node a process in a session of its own, so that a test can
signal or kill one), parameters set and lifecycle transitions requested over their services."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[2]
PARAMS_FILE = REPO / "config" / "rig.params.yaml"
DEADLINE_S = 60.0  # [s] discovery and reactions of a graph on a loaded 2-core machine
NODE_MODULES = {  # node name -> module, the separate-node graph
    "clock": "magbrake_sim.nodes.clock",
    "supply_circuit": "magbrake_sim.nodes.supply_circuit",
    "em_solver": "magbrake_sim.nodes.em_solver",
    "pad_dynamics": "magbrake_sim.nodes.pad_dynamics",
    "rig_sensors": "magbrake_sim.nodes.rig_sensors",
    "test_sequence": "magbrake_sim.nodes.test_sequence",
}
# Problems a clean exit must not print.
EXIT_PROBLEMS = ("Traceback", "Aborted", "terminate called", "Failed to publish",
                 "error_already_set")


def latest(probe: Any, msg_type: type, topic: Any, qos: Any = None) -> dict:
    """Subscribe; the returned dict's 'msg' is the newest message, 'all' every one."""
    from magbrake_sim.nodes.qos import qos_of

    box: dict = {"msg": None, "all": []}

    def keep(msg: Any) -> None:
        box["msg"] = msg
        box["all"].append(msg)
    probe.create_subscription(msg_type, topic.name, keep, qos if qos is not None else
                              qos_of(topic))
    return box


def diagnostics(probe: Any) -> dict[str, dict[str, Any]]:
    """Newest /diagnostics status per node name: its values plus 'level' (int), 'message',
    'stamp_ns' and 'levels' (every level seen)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from magbrake_sim.nodes.qos import qos_of
    from magbrake_sim.nodes.topics import DIAGNOSTICS

    seen: dict[str, dict[str, Any]] = {}

    def keep(msg: Any) -> None:
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for status in msg.status:
            name = status.name.lstrip("/")
            levels = seen.get(name, {}).get("levels", []) + [status.level[0]]
            seen[name] = {**{kv.key: kv.value for kv in status.values},
                          "level": status.level[0], "message": status.message,
                          "stamp_ns": stamp_ns, "levels": levels}
    probe.create_subscription(DiagnosticArray, DIAGNOSTICS.name, keep, qos_of(DIAGNOSTICS))
    return seen


def params_file(tmp_path: Path, name: str, **nodes: dict[str, Any]) -> Path:
    """A parameter file for ``nodes`` (node name -> parameters): give it after the rig's."""
    path = tmp_path / name
    path.write_text(yaml.safe_dump({node: {"ros__parameters": dict(values)}
                                    for node, values in nodes.items()}))
    return path


def start_nodes(graph: Any, *extra_params: Path, names: list[str] | None = None,
                log_level: str = "info") -> dict[str, Any]:
    """Start the graph's nodes, one process (and session) each, on config/rig.params.yaml and
    then ``extra_params``; returns name -> Popen."""
    ros = ["--ros-args", "--params-file", str(PARAMS_FILE)]
    for path in extra_params:
        ros += ["--params-file", str(path)]
    ros += ["--log-level", log_level]
    return {name: graph.start(name, "-m", NODE_MODULES[name], *ros)
            for name in (names or list(NODE_MODULES))}


def client(probe: Any, srv_type: type, name: str) -> Any:
    """The probe's client of service ``name`` (one per name: discovery once)."""
    clients = probe.__dict__.setdefault("_test_clients", {})
    if name not in clients:
        clients[name] = probe.create_client(srv_type, name)
    return clients[name]


def call(probe: Any, client: Any, request: Any, what: str) -> Any:
    """Call a service from the probe and wait for the reply."""
    probe.spin_until(client.service_is_ready, DEADLINE_S, f"the service of {what}")
    future = client.call_async(request)
    probe.spin_until(future.done, DEADLINE_S, f"the reply of {what}")
    return future.result()


def set_parameter(probe: Any, node: str, name: str, value: Any) -> Any:
    """``ros2 param set /node name value``; returns the SetParametersResult."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    reply = call(probe, client(probe, SetParameters, f"/{node}/set_parameters"),
                 SetParameters.Request(
        parameters=[Parameter(name, value=value).to_parameter_msg()]), f"{node}.{name}")
    return reply.results[0]


def change_state(probe: Any, node: str, transition_id: int) -> bool:
    """``ros2 lifecycle set /node <transition>``; True on success."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    return call(probe, client(probe, ChangeState, f"/{node}/change_state"),
                ChangeState.Request(transition=Transition(id=transition_id)),
                f"{node} transition {transition_id}").success


def lifecycle_state(probe: Any, node: str) -> str:
    from lifecycle_msgs.srv import GetState

    return call(probe, client(probe, GetState, f"/{node}/get_state"), GetState.Request(),
                f"{node} get_state").current_state.label
