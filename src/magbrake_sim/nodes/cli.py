"""``magbrake rig``: the ROS 2 graph from the venv (same options as the ``rig`` executable)."""
from __future__ import annotations

import argparse

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``rig`` to the magbrake CLI (imports rclpy only when it runs)."""
    from . import rig

    parser = subparsers.add_parser("rig", help="run the emulated rig as a ROS 2 graph",
                                   description=rig.__doc__.split("\n\n")[0])
    rig.build_parser(parser)
    parser.set_defaults(func=rig.run)
