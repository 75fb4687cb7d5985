"""Errors of the bridge's own. Every message names the file (or topic) and what is wrong.

They derive from :class:`magbrake_sim.errors.MagbrakeError`, so the ``magbrake`` command line
prints them as ``magbrake: error: ...`` and exits non-zero without a traceback.
"""
from __future__ import annotations

from magbrake_sim.errors import MagbrakeError

__all__ = [
    "BridgeError",
    "BagError",
    "BagExistsError",
    "BagTypeError",
    "CsvImportError",
    "ValidationError",
]


class BridgeError(MagbrakeError):
    """Base of every error rig_bridge raises on purpose."""


class BagError(BridgeError):
    """A bag cannot be read or written: missing, truncated, corrupt, empty or malformed."""


class BagExistsError(BagError):
    """The target of a write exists already; bags are never overwritten."""


class BagTypeError(BagError):
    """A message type is unknown, or a rig topic carries a type other than the expected one."""


class CsvImportError(BridgeError):
    """An acquisition CSV cannot be converted (missing column, non-monotonic time, NaN, ...)."""


class ValidationError(BridgeError):
    """A recording cannot be compared with the models (missing channels, core API missing)."""
