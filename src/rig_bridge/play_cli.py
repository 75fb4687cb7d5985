"""``magbrake bag play``: the player node, in this process (rclpy imported on use)."""
from __future__ import annotations

import argparse

from .node_args import add_play_arguments

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("play", help="replay a bag into the ROS graph (rate, loop, /clock)")
    add_play_arguments(p)
    p.set_defaults(func=_play)


def _play(args: argparse.Namespace) -> int:
    from .player import run

    return run(args)
