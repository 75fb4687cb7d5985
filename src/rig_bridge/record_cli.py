"""``magbrake bag record``: the recorder node, in this process (rclpy imported on use)."""
from __future__ import annotations

import argparse

from .node_args import add_record_arguments

__all__ = ["register", "add_arguments", "TIME_BASE_SIM", "TIME_BASE_RECEIVE"]

# What a bag's log times are (its metadata's custom_data ``time_base``).
TIME_BASE_SIM = "sim_time"  # simulation time: /clock when each message was received
TIME_BASE_RECEIVE = "receive_wall_time"  # the wall clock when each message was received


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The recorder's options (``magbrake bag record`` and ``magbrake_recorder``)."""
    add_record_arguments(parser)
    parser.add_argument(
        "--use-sim-time", action="store_true",
        help="stamp each message's log time with the simulation time (/clock) at receipt "
             "instead of the wall clock, as ros2 bag record --use-sim-time; also on when the "
             "node's use_sim_time parameter is true (the rig's config/rig.params.yaml sets it "
             "for every node: --ros-args --params-file config/rig.params.yaml)")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "record", help="record the rig's topics into a bag (MCAP) until SIGINT or --duration")
    add_arguments(p)
    p.set_defaults(func=_record)


def _record(args: argparse.Namespace) -> int:
    from .recorder import run

    return run(args)
