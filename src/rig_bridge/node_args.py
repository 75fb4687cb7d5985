"""Command-line options of the recorder and player, without importing rclpy (so that the
``magbrake`` command line stays fast and works where ROS is not installed)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Sequence

from .errors import BridgeError

__all__ = ["add_record_arguments", "add_play_arguments", "node_main"]


def node_main(
    prog: str,
    doc: str | None,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace, Sequence[str]], int],
    argv: Sequence[str] | None,
) -> int:
    """Entry point of a node executable: its options, then ``--ros-args ...`` for rclpy."""
    from rclpy.utilities import remove_ros_args

    full = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog=prog, description=(doc or "").split("\n")[0])
    add_arguments(parser)
    args = parser.parse_args(remove_ros_args(full)[1:])
    try:
        return run(args, full)
    except BridgeError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", "-o", type=Path, required=True,
                        help="bag folder to create (never overwritten)")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="topics to record (default: every /magbrake/ topic)")
    parser.add_argument("--all", dest="record_all", action="store_true",
                        help="with the default selection, also /clock, /diagnostics and /tf")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds [s] (default: until SIGINT)")
    parser.add_argument("--executor", choices=["events", "single"], default="events",
                        help="rclpy executor (default: events, the faster one)")


def add_play_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 folder (MCAP or sqlite3)")
    parser.add_argument("--rate", "-r", type=float, default=1.0, help="playback rate factor")
    parser.add_argument("--loop", "-l", action="store_true", help="start again at the end")
    parser.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                        help="start this many seconds [s] after the bag's start")
    parser.add_argument("--topics", nargs="+", default=[], metavar="TOPIC",
                        help="play only these topics (default: all)")
    parser.add_argument("--remap", "-m", action="append", default=[], metavar="OLD:=NEW",
                        help="publish topic OLD as NEW; repeatable")
    parser.add_argument("--clock", type=float, default=100.0, metavar="HZ",
                        help="publish /clock from the bag's time at this rate [Hz] (0: off)")
    parser.add_argument("--start-paused", action="store_true",
                        help="wait for ~/resume or ~/play_next before publishing")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="before playing, wait up to S seconds until every topic matched")
    parser.add_argument("--include-service-events", action="store_true",
                        help="also play /<service>/_service_event topics (skipped by default)")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress line")
