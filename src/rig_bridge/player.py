"""Player node: replays a bag into the graph the way ``ros2 bag play`` users expect.

Rate factor, loop, start offset, topic selection and remapping, ``/clock`` from the bag's
receive times, services ``~/pause``, ``~/resume``, ``~/toggle_paused`` and ``~/play_next``
(std_srvs/srv/Trigger), each topic offered with the QoS it was recorded with, and progress on
the console. Plays MCAP and sqlite3 bags of any ROS 2 tool whose types are installed.

Messages are published as the recorded CDR bytes (no decode/encode on the way). Timing: each
message is due at ``anchor_wall + (t_bag - anchor_bag) / rate``; a playback thread waits on a
condition variable until then, so pause/resume/stop take effect at once.
"""
from __future__ import annotations

import argparse
import collections
import sys
import threading
import time
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from .errors import BagTypeError, BridgeError
from .msgclass import message_class
from .qos import to_rclpy_qos
from .node_args import add_play_arguments, node_main
from .reader import BagReader, open_bag
from .topics import RIG_TOPIC_TYPES

__all__ = ["Player", "main", "run", "parse_remaps"]

PROGRESS_PERIOD_S = 0.5  # [s] console progress line
SWITCH_INTERVAL_S = 0.0005  # [s] GIL hand-over interval while playing
SPIN_NS = 200_000  # [ns] wait until this close to a message's due time, then spin
LATENESS_KEPT = 100_000  # [messages] publish lateness samples kept for the timing summary
_LOOP = object()  # marker between two passes over the bag


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """``["/a:=/b", ...]`` -> ``{"/a": "/b"}``."""
    out: dict[str, str] = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise BridgeError(f"--remap {item!r}: expected OLD:=NEW")
        out[old] = new
    return out


class Player(Node):
    def __init__(
        self,
        bag_path: Path,
        *,
        rate: float = 1.0,
        loop: bool = False,
        start_offset_s: float = 0.0,
        topics: Sequence[str] = (),
        remap: dict[str, str] | None = None,
        clock_hz: float = 100.0,
        start_paused: bool = False,
        progress: bool = True,
        node_name: str = "magbrake_player",
    ) -> None:
        if not rate > 0:
            raise BridgeError(f"rate must be > 0, got {rate}")
        if start_offset_s < 0:
            raise BridgeError(f"start offset must be >= 0 s, got {start_offset_s}")
        super().__init__(node_name)
        self.bag: BagReader = open_bag(bag_path, expected_types=RIG_TOPIC_TYPES)
        self.rate = float(rate)
        self.loop = loop
        self.remap = dict(remap or {})
        self.progress = progress
        self.clock_period_ns = int(1e9 / clock_hz) if clock_hz > 0 else 0
        self.begin_ns = self.bag.start_ns + int(round(start_offset_s * 1e9))
        if self.begin_ns > self.bag.end_ns:
            raise BridgeError(f"{bag_path}: start offset {start_offset_s} s is past the bag's end "
                              f"({self.bag.duration_ns * 1e-9:.3f} s).")
        bag_topics = {t.name: t for t in self.bag.topics()}
        if missing := [t for t in topics if t not in bag_topics]:
            raise BridgeError(f"{bag_path}: no topic {', '.join(missing)} in the bag.")
        self.selected = list(topics) or list(bag_topics)
        self.publishers_by_topic: dict[str, object] = {}
        for name in self.selected:
            info = bag_topics[name]
            try:
                cls = message_class(info.msgtype)
            except BagTypeError as exc:
                raise BagTypeError(f"{bag_path}: cannot play {name}: {exc}") from None
            self.publishers_by_topic[name] = self.create_publisher(
                cls, self.remap.get(name, name), to_rclpy_qos(info.qos))
        self.clock_pub = (self.create_publisher(Clock, "/clock", QoSProfile(depth=10))
                          if self.clock_period_ns else None)
        for srv, cb in (("pause", self._srv_pause), ("resume", self._srv_resume),
                        ("toggle_paused", self._srv_toggle), ("play_next", self._srv_play_next)):
            self.create_service(Trigger, f"~/{srv}", cb)
        # Playback state, shared with the playback thread under ``_cond``.
        self._cond = threading.Condition()
        self._paused = start_paused
        self._stopping = False
        self._pending: tuple | None = None
        self._messages = self._iterate()
        self._anchor_wall_ns = time.monotonic_ns()
        self._anchor_bag_ns = self.begin_ns
        self._position_ns = self.begin_ns
        self._last_clock_ns = 0
        self.published = 0
        # publish time - due time [ns] of each timed message: the player's own timing error
        self.lateness_ns: collections.deque[int] = collections.deque(maxlen=LATENESS_KEPT)
        self.finished = threading.Event()
        self._thread = threading.Thread(target=self._play, name="bag-player", daemon=True)
        if progress:
            self.create_timer(PROGRESS_PERIOD_S, self._print_progress)

    # -- playback ------------------------------------------------------------------------
    def start(self) -> None:
        with self._cond:
            self._peek()  # read the first chunk now, so that it does not delay message one
            self._anchor_wall_ns = time.monotonic_ns()
        self._thread.start()

    def _iterate(self) -> Iterator:
        while True:
            yield from self.bag.messages(topics=self.selected, start_ns=self.begin_ns)
            if not self.loop:
                return
            yield _LOOP

    def _peek(self) -> tuple | None:
        """The next message, with the loop marker handled (re-anchors time); None at the end."""
        while self._pending is None:
            item = next(self._messages, None)
            if item is None:
                return None
            if item is _LOOP:
                self._anchor_bag_ns = self._position_ns = self.begin_ns
                self._anchor_wall_ns = time.monotonic_ns()
                continue
            self._pending = item
        return self._pending

    def _bag_now(self, wall_ns: int) -> int:
        return self._anchor_bag_ns + int((wall_ns - self._anchor_wall_ns) * self.rate)

    def _publish_pending(self) -> None:
        conn, t_ns, raw = self._pending  # type: ignore[misc]
        self._pending = None
        self.publishers_by_topic[conn.topic].publish(bytes(raw))
        self._position_ns = t_ns
        self.published += 1

    def _publish_clock(self, wall_ns: int, bag_ns: int) -> None:
        if self.clock_pub is not None and wall_ns - self._last_clock_ns >= self.clock_period_ns:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
            self.clock_pub.publish(msg)
            self._last_clock_ns = wall_ns

    def _play(self) -> None:
        try:
            with self._cond:
                while not self._stopping:
                    now = time.monotonic_ns()
                    if self._paused:
                        self._publish_clock(now, self._position_ns)
                        self._cond.wait(self.clock_period_ns * 1e-9 or 0.1)
                        continue
                    item = self._peek()
                    if item is None:
                        break
                    due = self._anchor_wall_ns + int((item[1] - self._anchor_bag_ns) / self.rate)
                    self._publish_clock(now, min(self._bag_now(now), item[1]))
                    if due - now > SPIN_NS:
                        wait_ns = min(due - now - SPIN_NS, self.clock_period_ns or due - now)
                        self._cond.wait(wait_ns * 1e-9)
                        continue
                    while time.monotonic_ns() < due:
                        pass  # the last stretch: a timed wait wakes up ~0.1 ms late
                    self._publish_pending()
                    self.lateness_ns.append(time.monotonic_ns() - due)
        finally:
            self.finished.set()

    def stop(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join()
        for pub in self.publishers_by_topic.values():  # let reliable subscribers catch up
            if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=1))
        self.bag.close()

    # -- services ------------------------------------------------------------------------
    def set_paused(self, paused: bool) -> bool:
        """Returns whether the state changed."""
        with self._cond:
            if paused == self._paused:
                return False
            now = time.monotonic_ns()
            if paused:
                nxt = self._pending[1] if self._pending else self._position_ns
                self._position_ns = max(self._position_ns, min(self._bag_now(now), nxt))
            else:  # resume from where the bag time stood
                self._anchor_bag_ns, self._anchor_wall_ns = self._position_ns, now
            self._paused = paused
            self._cond.notify_all()
            return True

    def _srv_pause(self, request: Trigger.Request, response: Trigger.Response):
        response.success = self.set_paused(True)
        response.message = "paused" if response.success else "already paused"
        return response

    def _srv_resume(self, request: Trigger.Request, response: Trigger.Response):
        response.success = self.set_paused(False)
        response.message = "resumed" if response.success else "not paused"
        return response

    def _srv_toggle(self, request: Trigger.Request, response: Trigger.Response):
        with self._cond:
            paused = self._paused
        self.set_paused(not paused)
        response.success, response.message = True, "resumed" if paused else "paused"
        return response

    def _srv_play_next(self, request: Trigger.Request, response: Trigger.Response):
        with self._cond:
            if not self._paused:
                response.success, response.message = False, "play_next needs the player paused"
                return response
            item = self._peek()
            if item is None:
                response.success, response.message = False, "end of bag"
                return response
            topic, t_ns = item[0].topic, item[1]
            self._publish_pending()
            self._publish_clock(time.monotonic_ns() + self.clock_period_ns, t_ns)
        response.success = True
        response.message = f"{topic} at {t_ns} ns"
        return response

    # -- console -------------------------------------------------------------------------
    def progress_line(self) -> str:
        with self._cond:
            state = "PAUSED " if self._paused else "RUNNING"
            pos = self._position_ns if self._paused else min(
                self._bag_now(time.monotonic_ns()), self.bag.end_ns)
        elapsed_s = (max(pos, self.bag.start_ns) - self.bag.start_ns) * 1e-9
        total_s = self.bag.duration_ns * 1e-9
        pct = 100.0 * elapsed_s / total_s if total_s > 0 else 100.0
        return (f"[{state}] bag time {elapsed_s:9.3f} / {total_s:.3f} s ({pct:5.1f} %)  "
                f"published {self.published}")

    def timing_summary(self) -> str:
        """Publish lateness (publish time - due time) p50/p99 of the timed messages."""
        if not self.lateness_ns:
            return "timing: no timed message"
        late_us = np.asarray(self.lateness_ns, dtype=float) * 1e-3
        return (f"timing: publish lateness p50 {np.percentile(late_us, 50):.0f} us, "
                f"p99 {np.percentile(late_us, 99):.0f} us over {late_us.size} messages")

    def _print_progress(self) -> None:
        end = "\r" if sys.stderr.isatty() else "\n"
        print(self.progress_line(), end=end, file=sys.stderr, flush=True)


def _wait_for_subscribers(player: Player, executor, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and rclpy.ok():
        if all(p.get_subscription_count() > 0 for p in player.publishers_by_topic.values()):
            return
        executor.spin_once(timeout_sec=0.05)
    player.get_logger().warning(f"not every topic matched within {timeout_s} s; playing anyway")


def run(args: argparse.Namespace, ros_args: Sequence[str] | None = None) -> int:
    from .recorder import make_executor

    # The playback thread must get the GIL back as soon as a message is due: hand it over
    # every 0.5 ms instead of Python's default 5 ms.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    rclpy.init(args=ros_args)
    player = None
    executor = make_executor("single")
    try:
        player = Player(
            args.bag, rate=args.rate, loop=args.loop, start_offset_s=args.start_offset,
            topics=args.topics, remap=parse_remaps(args.remap), clock_hz=args.clock,
            start_paused=args.start_paused, progress=not args.quiet)
        executor.add_node(player)
        if args.wait_for_subscribers > 0:
            _wait_for_subscribers(player, executor, args.wait_for_subscribers)
        player.start()
        while rclpy.ok() and not player.finished.is_set():
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if player is not None:
            player.stop()
            if not args.quiet:
                print(("\n" if sys.stderr.isatty() else "") + player.progress_line(), file=sys.stderr)
                print(player.timing_summary(), file=sys.stderr)
            player.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``magbrake_player`` (``ros2 run magbrake_sim magbrake_player``)."""
    return node_main("magbrake_player", __doc__, add_play_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
