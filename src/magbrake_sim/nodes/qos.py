"""rclpy QoS profiles built from the plain settings in :mod:`.topics` (named once there)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .topics import LATCHED_STATUS, LOCKSTEP, RELIABLE_COMMAND, SENSOR_DATA, QoSSpec, TopicSpec

__all__ = ["profile", "qos_of", "SENSOR_DATA_QOS", "RELIABLE_COMMAND_QOS", "LATCHED_STATUS_QOS",
           "LOCKSTEP_QOS"]

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE,
                "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE,
               "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def profile(spec: QoSSpec) -> QoSProfile:
    """The rclpy profile of a plain QoS setting."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=spec.depth,
                      reliability=_RELIABILITY[spec.reliability],
                      durability=_DURABILITY[spec.durability])


def qos_of(topic: TopicSpec) -> QoSProfile:
    """The rclpy profile of a topic."""
    return profile(topic.qos)


SENSOR_DATA_QOS = profile(SENSOR_DATA)
RELIABLE_COMMAND_QOS = profile(RELIABLE_COMMAND)
LATCHED_STATUS_QOS = profile(LATCHED_STATUS)
LOCKSTEP_QOS = profile(LOCKSTEP)
