"""``magbrake bag record``: the recorder node, in this process (rclpy imported on use)."""
from __future__ import annotations

import argparse

from .node_args import add_record_arguments

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "record", help="record the rig's topics into a bag (MCAP) until SIGINT or --duration")
    add_record_arguments(p)
    p.set_defaults(func=_record)


def _record(args: argparse.Namespace) -> int:
    from .recorder import run

    return run(args)
