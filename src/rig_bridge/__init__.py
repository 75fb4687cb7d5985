"""rig_bridge: the magbrake rig's streams in ROS 2 bags (record, replay, import acquisition
CSV) and validation of the models against recordings. It knows bags and topics, not physics:
the comparison runs the physics core (``magbrake_sim.simulate``).

rclpy is needed only by the recorder and player nodes.
"""
from __future__ import annotations

from .errors import (
    BagError,
    BagExistsError,
    BagTypeError,
    BridgeError,
    CsvImportError,
    ValidationError,
)
from .reader import BagReader, open_bag
from .writer import BagWriter

__all__ = [
    "BagError", "BagExistsError", "BagReader", "BagTypeError", "BagWriter", "BridgeError",
    "CsvImportError", "ValidationError", "open_bag",
]
