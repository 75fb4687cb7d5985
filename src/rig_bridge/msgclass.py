"""The compiled (rosidl) Python class of a ROS type name, which rclpy needs to subscribe or
publish even raw bytes. For magbrake types that is the installed magbrake_msgs package."""
from __future__ import annotations

import importlib

from .errors import BagTypeError

__all__ = ["message_class"]


def message_class(typename: str) -> type:
    """``"pkg/msg/Type"`` -> the class; BagTypeError if its package is not installed."""
    parts = typename.split("/")
    if len(parts) != 3:
        raise BagTypeError(f"{typename!r} is not a ROS type name (expected pkg/msg/Type).")
    pkg, kind, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError):
        raise BagTypeError(
            f"message type {typename} has no Python type support installed "
            f"(install the {pkg} package into this environment).") from None
