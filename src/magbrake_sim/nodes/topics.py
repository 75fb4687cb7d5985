"""Topic and service names, message type names and QoS settings of the rig graph.

Plain constants, importable without rclpy (the bag bridge uses them); :mod:`.qos` turns the
QoS settings into rclpy profiles. Names are absolute so that bags recorded from the graph and
the bridge agree; run a second rig under another namespace with ``--ros-args -r __ns:=/rig2``
only if every name is remapped (``/magbrake`` -> ``/rig2/magbrake``).

Message fields end in lower-case SI unit symbols (rosidl allows no capitals): ``_v`` volt,
``_a`` ampere, ``_n`` newton, ``_nm`` newton metre, ``_wb`` weber, ``_h`` henry, ``_j``
joule, ``_k`` kelvin, ``_ohm`` ohm, ``_m`` metre, ``_s`` second.
"""
from __future__ import annotations

from typing import Final, NamedTuple

__all__ = [
    "TopicSpec", "QoSSpec", "SENSOR_DATA", "RELIABLE_COMMAND", "LATCHED_STATUS", "LOCKSTEP",
    "CLOCK", "TICK", "STEP_DONE", "CLOCK_STATUS", "CIRCUIT_STATE", "MAGNETIC_STATE", "PAD_STATE",
    "SEQUENCE_STATUS",
    "SUPPLY_COMMAND", "ACTUATOR_COMMAND", "INSTRUMENT_READINGS", "DIAGNOSTICS", "TF",
    "TF_STATIC", "MARKERS", "TOPICS", "SRV_START", "SRV_PAUSE", "SRV_RESUME", "SRV_STEP",
    "SERVICES", "RAIL_FRAME", "pad_frame", "LOCKSTEP_OUTPUTS",
]


class QoSSpec(NamedTuple):
    """A QoS profile as plain values (see rclpy.qos): what :mod:`.qos` builds from."""

    name: str
    reliability: str  # "reliable" | "best_effort"
    durability: str  # "volatile" | "transient_local"
    depth: int  # history depth (keep last)


# Named once. Sensor streams may drop a sample rather than delay the next one; commands and
# the lockstep exchange must arrive (a lost tick message would stall the clock); status is
# latched so that a late joiner (a bridge, a GUI, a test) sees the current state at once.
SENSOR_DATA: Final = QoSSpec("sensor_data", "best_effort", "volatile", 10)
RELIABLE_COMMAND: Final = QoSSpec("reliable_command", "reliable", "volatile", 10)
LATCHED_STATUS: Final = QoSSpec("latched_status", "reliable", "transient_local", 1)
# The lockstep exchange: reliable, and deep enough that a burst of fast ticks never overwrites
# a sample before the subscriber took it (the clock opens at most one tick ahead anyway).
LOCKSTEP: Final = QoSSpec("lockstep", "reliable", "volatile", 100)


class TopicSpec(NamedTuple):
    """One topic: absolute name, ROS type name ("pkg/msg/Type") and its QoS."""

    name: str
    type: str
    qos: QoSSpec


# Simulation time (rosgraph_msgs/Clock), the standard topic every use_sim_time node reads.
CLOCK: Final = TopicSpec("/clock", "rosgraph_msgs/msg/Clock", RELIABLE_COMMAND)
# Lockstep protocol: the clock opens tick n, participants publish their outputs and acknowledge.
TICK: Final = TopicSpec("/magbrake/clock/tick", "magbrake_msgs/msg/Tick", LOCKSTEP)
STEP_DONE: Final = TopicSpec("/magbrake/clock/step_done", "magbrake_msgs/msg/StepDone", LOCKSTEP)
CLOCK_STATUS: Final = TopicSpec(
    "/magbrake/clock/status", "magbrake_msgs/msg/ClockStatus", LATCHED_STATUS)
# Simulated physics, one message per tick (reliable: the next stage needs every one of them).
CIRCUIT_STATE: Final = TopicSpec(
    "/magbrake/circuit/state", "magbrake_msgs/msg/CircuitState", LOCKSTEP)
MAGNETIC_STATE: Final = TopicSpec(
    "/magbrake/em/state", "magbrake_msgs/msg/MagneticState", LOCKSTEP)
PAD_STATE: Final = TopicSpec("/magbrake/pads/state", "magbrake_msgs/msg/PadState", LOCKSTEP)
SEQUENCE_STATUS: Final = TopicSpec(
    "/magbrake/sequence/status", "magbrake_msgs/msg/SequenceStatus", LATCHED_STATUS)
# Commands, from the test sequence or an external controller.
SUPPLY_COMMAND: Final = TopicSpec(
    "/magbrake/command/supply_voltage", "magbrake_msgs/msg/SupplyCommand", RELIABLE_COMMAND)
ACTUATOR_COMMAND: Final = TopicSpec(
    "/magbrake/command/actuator_force", "magbrake_msgs/msg/ActuatorCommand", RELIABLE_COMMAND)
# What the real rig's acquisition publishes (emulated instruments).
INSTRUMENT_READINGS: Final = TopicSpec(
    "/magbrake/instruments/readings", "magbrake_msgs/msg/InstrumentReadings",
    QoSSpec("readings", "reliable", "volatile", 100))  # any reader; 0.1 s of samples at 1 kHz
# Standard topics.
DIAGNOSTICS: Final = TopicSpec(
    "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", RELIABLE_COMMAND)
TF: Final = TopicSpec("/tf", "tf2_msgs/msg/TFMessage", RELIABLE_COMMAND)
TF_STATIC: Final = TopicSpec("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED_STATUS)
MARKERS: Final = TopicSpec(
    "/magbrake/markers", "visualization_msgs/msg/MarkerArray", LATCHED_STATUS)

TOPICS: Final[tuple[TopicSpec, ...]] = (
    CLOCK, TICK, STEP_DONE, CLOCK_STATUS, CIRCUIT_STATE, MAGNETIC_STATE, PAD_STATE,
    SEQUENCE_STATUS, SUPPLY_COMMAND, ACTUATOR_COMMAND, INSTRUMENT_READINGS,
    DIAGNOSTICS, TF, TF_STATIC, MARKERS,
)

# The per-tick outputs of the physics participants (stamped t_n, carrying the tick index n).
LOCKSTEP_OUTPUTS: Final[tuple[TopicSpec, ...]] = (
    CIRCUIT_STATE, MAGNETIC_STATE, PAD_STATE)

# Clock services (std_srvs/srv/Trigger, except step).
SRV_START: Final = ("/magbrake/clock/start", "std_srvs/srv/Trigger")
SRV_PAUSE: Final = ("/magbrake/clock/pause", "std_srvs/srv/Trigger")
SRV_RESUME: Final = ("/magbrake/clock/resume", "std_srvs/srv/Trigger")
SRV_STEP: Final = ("/magbrake/clock/step", "magbrake_msgs/srv/Step")
SERVICES: Final = (SRV_START, SRV_PAUSE, SRV_RESUME, SRV_STEP)

# TF frames: the rail head's top surface, and one frame per pad face centre.
RAIL_FRAME: Final = "rail"


def pad_frame(index: int) -> str:
    """TF frame of pad ``index`` (0-based) : ``pad_1``, ``pad_2``, ..."""
    return f"pad_{index + 1}"
