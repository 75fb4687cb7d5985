"""rig_bridge: the magbrake rig's streams in ROS 2 bags (record, replay, import acquisition
files) and validation of the models against recordings. It knows bags and topics, not physics:
the comparison runs the physics core (``magbrake_sim.simulate``).

rclpy is needed only by the recorder and player nodes. Public names are imported on first use,
so ``import rig_bridge`` (and a command that needs only the reader) loads no writer.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from magbrake_sim._lazy import lazy_package

__all__ = [
    "BagError", "BagExistsError", "BagReader", "BagTypeError", "BagWriter", "BridgeError",
    "CsvImportError", "ValidationError", "open_bag",
]

if TYPE_CHECKING:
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

lazy_package(__name__, {
    **{name: "errors" for name in ("BagError", "BagExistsError", "BagTypeError", "BridgeError",
                                   "CsvImportError", "ValidationError")},
    "BagReader": "reader", "open_bag": "reader", "BagWriter": "writer",
})
