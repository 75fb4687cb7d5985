"""Recorder node: subscribes to the rig's topics and writes every message it receives into a
rosbag2 bag (MCAP, definitions embedded, QoS as offered) with :class:`~.writer.BagWriter`.

- Topics: an explicit list, or every topic under ``/magbrake/`` (plus ``/clock`` and
  ``/diagnostics`` with ``--all``), discovered as publishers appear.
- Callbacks only queue the raw CDR bytes with their receive time; a writer thread does the file
  I/O, so a slow disk never blocks the executor.
- Log time: the wall clock at receipt, or with ``--use-sim-time`` (or the node's
  ``use_sim_time`` parameter, which the rig's parameter file sets for every node) the
  simulation time, /clock, at receipt; 0 before the first /clock message. The bag's
  ``custom_data: time_base`` says which (``sim_time`` or ``receive_wall_time``). A lockstep
  graph runs slower or faster than real time, so only its simulation time lines up with the
  readings' header stamps.
- SIGINT/SIGTERM finalise the bag. An abrupt kill leaves ``<out>.partial`` readable by
  ``magbrake bag recover``; lost: the messages received in the last chunk period (0.1 s by
  default) plus the writer queue's backlog (drained every ``DRAIN_PERIOD_S``).
"""
from __future__ import annotations

import argparse
import collections
import sys
import threading
import time
from pathlib import Path
from typing import Sequence

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from .errors import BagTypeError, BridgeError
from .msgclass import message_class
from .node_args import node_main
from .qos import subscription_qos, to_bag_qos
from .record_cli import TIME_BASE_RECEIVE, TIME_BASE_SIM, add_arguments
from .topics import MAGBRAKE_PREFIX
from .writer import DEFAULT_CHUNK_PERIOD_NS, BagWriter

__all__ = ["Recorder", "main", "run"]

DRAIN_PERIOD_S = 0.01  # [s] writer thread wake-up: bounds the unwritten backlog on a kill
DISCOVERY_PERIOD_S = 0.2  # [s] how often new publishers are looked for
_ALSO_WITH_ALL = ("/clock", "/diagnostics", "/tf", "/tf_static")


class _BagThread(threading.Thread):
    """Owns the BagWriter: every bag call happens here, in queue order."""

    def __init__(self, bag: BagWriter) -> None:
        super().__init__(name="bag-writer", daemon=True)
        self.bag = bag
        self.queue: collections.deque = collections.deque()
        self.stop_event = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            while not self.stop_event.is_set():
                self._drain()
                self.bag.flush_due()
                self.stop_event.wait(DRAIN_PERIOD_S)
            self._drain()
        except BaseException as exc:  # reported by the node, never swallowed
            self.error = exc

    def _drain(self) -> None:
        q, bag = self.queue, self.bag
        while q:
            item = q.popleft()
            if item[0] is None:  # (None, topic, type, qos): a new topic
                bag.add_topic(item[1], item[2], qos=item[3])
            else:
                bag.write(item[0], item[1], item[2])


class Recorder(Node):
    def __init__(
        self,
        out: Path,
        *,
        topics: Sequence[str] = (),
        record_all: bool = False,
        chunk_period_ns: int = DEFAULT_CHUNK_PERIOD_NS,
        node_name: str = "magbrake_recorder",
        use_sim_time: bool = False,
    ) -> None:
        super().__init__(node_name)
        if use_sim_time:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.wanted = set(topics)
        self.record_all = record_all
        self.received: collections.Counter[str] = collections.Counter()
        self._subs: dict[str, object] = {}
        self._skipped: set[str] = set()
        self.bag = BagWriter(out, chunk_period_ns=chunk_period_ns,
                             custom_data={"recorder": "rig_bridge.recorder",
                                          "time_base": (TIME_BASE_SIM if self.sim_time
                                                        else TIME_BASE_RECEIVE)})
        self.bag.open()
        self._thread = _BagThread(self.bag)
        self._thread.start()
        self._discover()
        # on the steady clock: with sim time the node's clock stands still until /clock runs
        self.create_timer(DISCOVERY_PERIOD_S, self._discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        what = ", ".join(sorted(self.wanted)) if self.wanted else f"every {MAGBRAKE_PREFIX}* topic"
        base = "simulation time (/clock)" if self.sim_time else "wall-clock receive time"
        self.get_logger().info(f"recording {what} into {out}, log time: {base}")

    def _selected(self, topic: str) -> bool:
        if self.wanted:
            return topic in self.wanted
        return topic.startswith(MAGBRAKE_PREFIX) or (self.record_all and topic in _ALSO_WITH_ALL)

    def _discover(self) -> None:
        if self._thread.error is not None:
            raise BridgeError(f"{self.bag.path}: writing failed: {self._thread.error}")
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in self._skipped or not self._selected(topic):
                continue
            offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
            if not offered:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            msgtype = types[0]
            try:
                cls = message_class(msgtype)
            except BagTypeError as exc:
                self.get_logger().error(f"not recording {topic}: {exc}")
                self._skipped.add(topic)
                continue
            # Registered in the bag before the first message can be queued.
            self._thread.queue.append((None, topic, msgtype, [to_bag_qos(q) for q in offered]))
            self._subs[topic] = self.create_subscription(
                cls, topic, self._callback(topic), subscription_qos(offered), raw=True)
            self.get_logger().info(f"recording {topic} [{msgtype}]")

    def _callback(self, topic: str):
        queue, received = self._thread.queue, self.received
        if self.sim_time:
            clock = self.get_clock()

            def on_message(data: bytes) -> None:
                queue.append((topic, clock.now().nanoseconds, data))  # /clock at receipt [ns]
                received[topic] += 1
        else:
            def on_message(data: bytes) -> None:
                queue.append((topic, time.time_ns(), data))  # receive time [ns], like ros2 bag
                received[topic] += 1

        return on_message

    def finish(self) -> Path | None:
        """Stop the writer thread, write what is queued and finalise the bag."""
        self._thread.stop_event.set()
        self._thread.join()
        if self._thread.error is not None:
            self.bag.abort()
            raise BridgeError(f"{self.bag.path}: writing failed: {self._thread.error}")
        path = self.bag.close()
        total = sum(self.bag.counts.values())
        # print, not the logger: after SIGINT the context (and /rosout) is gone already
        print(f"[magbrake_recorder] wrote {total} messages to {path}", file=sys.stderr)
        return path


def make_executor(kind: str):
    """``single``: rclpy's SingleThreadedExecutor; ``events``: the C++ EventsExecutor
    (rclpy.experimental), several times faster per message."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def spin(node: Node, *, executor_kind: str, duration_s: float | None) -> None:
    """Spin until SIGINT/SIGTERM (rclpy's handlers shut the context down) or ``duration_s``."""
    executor = make_executor(executor_kind)
    executor.add_node(node)
    deadline = None if duration_s is None else time.monotonic() + duration_s
    try:
        while rclpy.ok() and (deadline is None or time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()


def run(args: argparse.Namespace, ros_args: Sequence[str] | None = None) -> int:
    rclpy.init(args=list(ros_args) if ros_args is not None else None)
    recorder = None
    try:
        recorder = Recorder(args.out, topics=args.topics, record_all=args.record_all,
                            use_sim_time=getattr(args, "use_sim_time", False))
        spin(recorder, executor_kind=args.executor, duration_s=args.duration)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None:
            recorder.finish()
            recorder.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``magbrake_recorder`` (``ros2 run magbrake_sim magbrake_recorder``)."""
    return node_main("magbrake_recorder", __doc__, add_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
