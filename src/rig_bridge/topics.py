"""The rig's topics as the bridge needs them: names and expected types (from the node
package's ``magbrake_sim.nodes.topics``, importable without rclpy) and their QoS as rosbags
records, so bags written without a live graph still carry the QoS the graph offers."""
from __future__ import annotations

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from magbrake_sim.nodes import topics as graph

__all__ = [
    "MAGBRAKE_PREFIX",
    "RIG_TOPIC_TYPES",
    "INSTRUMENTS",
    "SUPPLY_COMMAND",
    "ACTUATOR_COMMAND",
    "PAD_STATE",
    "CIRCUIT_STATE",
    "INFINITE_DURATION",
    "bag_qos",
]

MAGBRAKE_PREFIX = "/magbrake/"
INSTRUMENTS = graph.INSTRUMENT_READINGS
SUPPLY_COMMAND = graph.SUPPLY_COMMAND
ACTUATOR_COMMAND = graph.ACTUATOR_COMMAND
PAD_STATE = graph.PAD_STATE
CIRCUIT_STATE = graph.CIRCUIT_STATE

# Topic name -> the only type a bag may carry on it (checked on reading for validation/play).
RIG_TOPIC_TYPES: dict[str, str] = {t.name: t.type for t in graph.TOPICS}

INFINITE_DURATION = QosTime(2147483647, 4294967295)  # rmw's "infinite", as ros2 bag writes it


def bag_qos(spec: graph.QoSSpec) -> Qos:
    """The rosbags QoS record of a graph QoS setting (keep last ``depth``)."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=spec.depth,
        reliability=QosReliability[spec.reliability.upper()],
        durability=QosDurability[spec.durability.upper()],
        deadline=INFINITE_DURATION,
        lifespan=INFINITE_DURATION,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE_DURATION,
        avoid_ros_namespace_conventions=False,
    )
