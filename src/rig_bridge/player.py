"""Player node: replays a bag into the graph the way ``ros2 bag play`` users expect.

Rate factor, loop, start offset, topic selection and remapping, ``/clock`` from the bag's
receive times, services ``~/pause``, ``~/resume``, ``~/toggle_paused`` and ``~/play_next``
(std_srvs/srv/Trigger), each topic offered with the QoS it was recorded with, and progress on
the console. Plays MCAP and sqlite3 bags of any ROS 2 tool whose types are installed;
service-event topics only when asked (``--include-service-events``).

Messages are published as the recorded CDR bytes, read raw from the storage (no decode/encode
on the way). Timing: each message is due at ``anchor_wall + (t_bag - anchor_bag) / rate``. A
playback thread publishes every message already due in one batch, then waits on a condition
variable until the next one is due; the condition's lock is held only to read and change the
playback state, never while publishing, so the services answer at once even when the player
is behind schedule. When it cannot keep the requested rate it says so with the rate it
achieves. Reliable topics get a queue deep enough for their rate and the player waits for
their subscribers' acknowledgements every half queue, so they arrive complete.

SIGINT and SIGTERM stop playback and exit 0; a failed publish ends the command with status 1
and says how many messages it got through.
"""
from __future__ import annotations

import argparse
import collections
import contextlib
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from .errors import BagTypeError, BridgeError
from .msgclass import message_class
from .node_args import add_play_arguments, node_main
from .qos import to_rclpy_qos
from .reader import BagReader, is_service_event, open_bag
from .topics import RIG_TOPIC_TYPES

__all__ = ["Player", "main", "run", "parse_remaps"]

PROGRESS_PERIOD_S = 0.5  # [s] console progress line
SWITCH_INTERVAL_S = 0.0005  # [s] GIL hand-over interval while playing
SPIN_NS = 200_000  # [ns] wait until this close to a message's due time, then spin
LATENESS_KEPT = 100_000  # [messages] publish lateness samples kept for the timing summary
BATCH_MESSAGES = 2048  # [messages] most published between two looks at the playback state
RATE_CHECK_NS = 500_000_000  # [ns] how often the player compares its progress with the rate
BEHIND_WARN_NS = 100_000_000  # [ns] behind schedule by more than this: warn with the rate
WARN_EVERY_NS = 5_000_000_000  # [ns] at most one such warning this often
RELIABLE_QUEUE_S = 1.0  # [s] of a reliable topic's messages (at the playback rate) queued
RELIABLE_MAX_DEPTH = 10_000  # [messages] cap of that queue
ACK_TIMEOUT_S = 5.0  # [s] waiting this long for reliable subscribers' acknowledgements: warn
ACK_STEP_S = 0.5  # [s] the wait for acknowledgements looks at a stop request this often
_LOOP = object()  # marker between two passes over the bag
_WAIT, _AGAIN, _END = "wait", "again", "end"


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """``["/a:=/b", ...]`` -> ``{"/a": "/b"}``."""
    out: dict[str, str] = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise BridgeError(f"--remap {item!r}: expected OLD:=NEW")
        out[old] = new
    return out


def reliable_depth(recorded_depth: int, count: int, duration_ns: int, rate: float) -> int:
    """Queue depth of a reliable topic: its messages of RELIABLE_QUEUE_S at the playback
    rate, at least the recorded depth, at most RELIABLE_MAX_DEPTH."""
    topic_hz = (count - 1) / (duration_ns * 1e-9) if count > 1 and duration_ns > 0 else 0.0
    need = math.ceil(topic_hz * rate * RELIABLE_QUEUE_S)
    return max(2, min(RELIABLE_MAX_DEPTH, max(recorded_depth, need)))


class _Reliable:
    """Flow control of one reliable publisher: every half queue, wait until its subscribers
    acknowledged everything (a keep-last queue would otherwise drop what they have not)."""

    def __init__(self, pub: Any, topic: str, warn: Callable[[str], None],
                 stopping: Callable[[], bool]) -> None:
        self.pub, self.topic, self.warn, self.stopping = pub, topic, warn, stopping
        self.every = max(1, pub.qos_profile.depth // 2)
        self.left = self.every
        self.warned = False

    def sent(self) -> None:
        self.left -= 1
        if self.left <= 0:
            self.left = self.every
            self.drain()

    def drain(self) -> None:
        """Wait until every subscriber acknowledged all sent, or a stop request; warns once
        when that takes longer than ACK_TIMEOUT_S (a slow or stuck subscriber)."""
        waited_s = 0.0
        while not self.pub.wait_for_all_acked(Duration(seconds=ACK_STEP_S)):
            waited_s += ACK_STEP_S
            if self.stopping():
                return
            if waited_s >= ACK_TIMEOUT_S and not self.warned:
                self.warned = True
                self.warn(f"{self.topic}: waiting for its subscribers' acknowledgements for "
                          f"{waited_s:g} s (reliable: the player waits for them)")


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
        include_service_events: bool = False,
        node_name: str = "magbrake_player",
    ) -> None:
        if not rate > 0:
            raise BridgeError(f"rate must be > 0, got {rate}")
        if start_offset_s < 0:
            raise BridgeError(f"start offset must be >= 0 s, got {start_offset_s}")
        bag = open_bag(bag_path, expected_types=RIG_TOPIC_TYPES, decode=False)
        try:
            super().__init__(node_name)
            self._setup(bag, bag_path, rate, loop, start_offset_s, topics, remap, clock_hz,
                        start_paused, progress, include_service_events)
        except BaseException:
            bag.close()
            raise

    def _setup(self, bag: BagReader, bag_path: Path, rate: float, loop: bool,
               start_offset_s: float, topics: Sequence[str], remap: dict[str, str] | None,
               clock_hz: float, start_paused: bool, progress: bool,
               include_service_events: bool) -> None:
        self.bag = bag
        self.rate = float(rate)
        self.loop = loop
        self.remap = dict(remap or {})
        self.progress = progress
        self.clock_period_ns = int(1e9 / clock_hz) if clock_hz > 0 else 0
        self.begin_ns = bag.start_ns + int(round(start_offset_s * 1e9))
        if self.begin_ns > bag.end_ns:
            raise BridgeError(f"{bag_path}: start offset {start_offset_s} s is past the bag's end "
                              f"({bag.duration_ns * 1e-9:.3f} s).")
        bag_topics = {t.name: t for t in bag.topics()}
        if missing := [t for t in topics if t not in bag_topics]:
            raise BridgeError(f"{bag_path}: no topic {', '.join(missing)} in the bag.")
        self.skipped_service_events = [] if topics or include_service_events else sorted(
            t for t, info in bag_topics.items() if is_service_event(t) and info.count)
        self.selected = list(topics) or [
            t for t, info in bag_topics.items()
            if info.count and t not in self.skipped_service_events]
        classes, unplayable = {}, []
        for name in self.selected:
            try:
                classes[name] = message_class(bag_topics[name].msgtype)
            except BagTypeError:
                unplayable.append(f"{name} ({bag_topics[name].msgtype})")
        if unplayable:
            raise BagTypeError(
                f"{bag_path}: cannot play {', '.join(unplayable)}: no Python type support "
                "installed for the type (install its package into this environment, or "
                "leave the topic out with --topics).")
        self.publishers_by_topic: dict[str, Any] = {}
        self._reliable: dict[str, _Reliable] = {}
        for name in self.selected:
            info = bag_topics[name]
            qos = to_rclpy_qos(info.qos)
            if qos.reliability == ReliabilityPolicy.RELIABLE:
                qos.depth = reliable_depth(qos.depth, info.count, bag.duration_ns, self.rate)
            pub: Publisher[Any] = self.create_publisher(classes[name], self.remap.get(name, name),
                                                        qos)
            self.publishers_by_topic[name] = pub
            if qos.reliability == ReliabilityPolicy.RELIABLE:
                self._reliable[name] = _Reliable(pub, name, self._warn,
                                                 lambda: self._stopping)
        self.total = sum(bag_topics[t].count for t in self.selected)  # [messages] one pass
        self.clock_pub = (self.create_publisher(Clock, "/clock", QoSProfile(depth=10))
                          if self.clock_period_ns else None)
        for srv, cb in (("pause", self._srv_pause), ("resume", self._srv_resume),
                        ("toggle_paused", self._srv_toggle), ("play_next", self._srv_play_next)):
            self.create_service(Trigger, f"~/{srv}", cb)
        # Playback state (paused, anchors, position) under ``_cond``; the message stream and
        # the pending message under ``_read_lock`` (playback thread and play_next).
        self._cond = threading.Condition()
        self._read_lock = threading.Lock()
        self._paused = start_paused
        self._stopping = False
        self._epoch = 0  # changes with every pause/resume/loop: a batch's anchors are stale
        self._pending: tuple | None = None
        self._messages = self._iterate()
        self._anchor_wall_ns = time.monotonic_ns()
        self._anchor_bag_ns = self.begin_ns
        self._position_ns = self.begin_ns
        self._last_clock_ns = 0
        self.published = 0
        self.error: str | None = None  # why playback failed, None if it did not
        self._check_wall_ns = 0
        self._check_bag_ns = self.begin_ns
        self._check_published = 0
        self._last_warning_ns = 0
        # publish time - due time [ns] of each timed message: the player's own timing error
        self.lateness_ns: collections.deque[int] = collections.deque(maxlen=LATENESS_KEPT)
        self.finished = threading.Event()
        self._thread = threading.Thread(target=self._play, name="bag-player", daemon=True)
        self._publish_by_id = {c.id: self.publishers_by_topic[c.topic].publish
                               for c in bag.connections if c.topic in self.publishers_by_topic}
        # The batch path: each publisher's handle entered once per batch (what Publisher.publish
        # does per message) and its publish_raw called directly; Publisher.publish otherwise.
        self._handles = [p.handle for p in self.publishers_by_topic.values()]
        self._raw_by_id = ({c.id: self.publishers_by_topic[c.topic].handle.publish_raw
                            for c in bag.connections if c.topic in self.publishers_by_topic}
                           if all(hasattr(h, "publish_raw") for h in self._handles) else None)
        self._reliable_by_id = {c.id: self._reliable[c.topic]
                                for c in bag.connections if c.topic in self._reliable}
        if progress:
            self.create_timer(PROGRESS_PERIOD_S, self._print_progress)

    def _warn(self, text: str) -> None:
        self.get_logger().warning(text)

    # -- playback ------------------------------------------------------------------------
    def start(self) -> None:
        with self._read_lock:
            self._peek()  # read the first chunk now, so that it does not delay message one
        with self._cond:
            self._anchor_wall_ns = self._check_wall_ns = time.monotonic_ns()
        self._thread.start()

    def _iterate(self) -> Iterator:
        start = self.begin_ns if self.begin_ns > self.bag.start_ns else None
        while True:
            yield from self.bag.messages(topics=self.selected, start_ns=start)
            if not self.loop:
                return
            yield _LOOP

    def _peek(self) -> tuple | None:
        """The next message (under ``_read_lock``), the loop marker handled (re-anchors
        time); None at the end."""
        while self._pending is None:
            item = next(self._messages, None)
            if item is None:
                return None
            if item is _LOOP:
                with self._cond:
                    self._anchor_bag_ns = self._position_ns = self.begin_ns
                    self._anchor_wall_ns = time.monotonic_ns()
                    self._epoch += 1
                continue
            self._pending = item
        return self._pending

    def _bag_now(self, wall_ns: int) -> int:
        return self._anchor_bag_ns + int((wall_ns - self._anchor_wall_ns) * self.rate)

    def _publish_one(self, item: tuple) -> None:
        conn, t_ns, raw = item
        self._publish_by_id[conn.id](raw)
        if (flow := self._reliable_by_id.get(conn.id)) is not None:
            flow.sent()
        self.published += 1
        self._position_ns = t_ns

    def _publish_clock(self, wall_ns: int, bag_ns: int) -> None:
        if self.clock_pub is not None and wall_ns - self._last_clock_ns >= self.clock_period_ns:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(bag_ns, 1_000_000_000)
            self.clock_pub.publish(msg)
            self._last_clock_ns = wall_ns

    def _play(self) -> None:
        try:
            self._loop()
            for flow in self._reliable.values():  # played: let reliable subscribers catch up
                flow.drain()
        except Exception as exc:  # a publish or read failed: say how far it got
            if not self._stopping and self.context.ok():
                where = f"{self.published} of {self.total} messages" + (
                    " (looping)" if self.loop else "")
                self.error = f"playback failed after {where}: {exc}"
        finally:
            self.finished.set()

    def _loop(self) -> None:
        cond = self._cond
        while True:
            with cond:
                if self._stopping:
                    return
                if self._paused:
                    self._publish_clock(time.monotonic_ns(), self._position_ns)
                    cond.wait(self.clock_period_ns * 1e-9 or 0.1)
                    continue
                anchors = (self._anchor_wall_ns, self._anchor_bag_ns, self._epoch)
            with self._read_lock, contextlib.ExitStack() as handles:
                if self._raw_by_id is not None:
                    for handle in self._handles:
                        handles.enter_context(handle)
                status, due_ns = self._batch(*anchors)
            if status == _END:
                return
            if status == _WAIT:
                with cond:
                    wait_ns = due_ns - time.monotonic_ns() - SPIN_NS
                    if wait_ns > 0 and self._epoch == anchors[2] and not self._stopping:
                        cond.wait(min(wait_ns, self.clock_period_ns or wait_ns) * 1e-9)

    def _batch(self, anchor_wall: int, anchor_bag: int, epoch: int) -> tuple[str, int]:
        """Publish the messages due now (at most BATCH_MESSAGES). Returns (_WAIT, due time
        [ns] of the next message), (_AGAIN, 0) or (_END, 0)."""
        rate, now_ns = self.rate, time.monotonic_ns
        publish, reliable = self._raw_by_id or self._publish_by_id, self._reliable_by_id
        pending = self._peek()
        wall = now_ns()
        limit = anchor_bag + int((wall - anchor_wall) * rate)  # bag time now [ns]
        self._publish_clock(wall, min(limit, pending[1]) if pending else limit)
        sent, t_ns, status, due = 0, self._position_ns, _AGAIN, 0
        try:
            while sent < BATCH_MESSAGES:
                item = self._pending or self._peek()
                if item is None:
                    status = _END
                    break
                if self._epoch != epoch:  # a loop re-anchored time
                    break
                conn, t_ns_next, raw = item
                if t_ns_next > limit:
                    wall = now_ns()
                    limit = anchor_bag + int((wall - anchor_wall) * rate)
                    if t_ns_next > limit:
                        due = anchor_wall + int((t_ns_next - anchor_bag) / rate)
                        if due - wall > SPIN_NS:
                            status = _WAIT
                            break
                        while now_ns() < due:
                            pass  # the last stretch: a timed wait wakes up late
                        wall = now_ns()
                    self.lateness_ns.append(wall - anchor_wall
                                            - int((t_ns_next - anchor_bag) / rate))
                    if self._paused or self._stopping:
                        break
                self._pending = None
                publish[conn.id](raw)
                if (flow := reliable.get(conn.id)) is not None:
                    flow.sent()
                sent += 1
                t_ns = t_ns_next
        finally:  # also when a publish or read fails: the count says how far it got
            self.published += sent
            self._position_ns = t_ns
        self._check_rate(wall, status)
        return status, due

    def _check_rate(self, wall_ns: int, status: str) -> None:
        """Every RATE_CHECK_NS, warn with the achieved rate if playback is behind schedule."""
        if status == _WAIT or wall_ns - self._check_wall_ns < RATE_CHECK_NS:
            if status == _WAIT:  # on time: restart the window
                self._check_wall_ns, self._check_bag_ns = wall_ns, self._position_ns
                self._check_published = self.published
            return
        behind_ns = (wall_ns - self._anchor_wall_ns
                     - int((self._position_ns - self._anchor_bag_ns) / self.rate))
        span_ns = wall_ns - self._check_wall_ns
        if behind_ns > BEHIND_WARN_NS and wall_ns - self._last_warning_ns > WARN_EVERY_NS:
            factor = (self._position_ns - self._check_bag_ns) / span_ns
            msgs = (self.published - self._check_published) / (span_ns * 1e-9)
            self._warn(f"cannot keep rate {self.rate:g}: playing at rate {factor:.3g} "
                       f"({msgs:,.0f} msg/s), {behind_ns * 1e-9:.2f} s behind schedule")
            self._last_warning_ns = wall_ns
        self._check_wall_ns, self._check_bag_ns = wall_ns, self._position_ns
        self._check_published = self.published

    def request_stop(self) -> None:
        """Ask playback to stop (safe from a signal handler: sets a flag only)."""
        self._stopping = True

    def stop(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join()
        if self.context.ok():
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
            self._epoch += 1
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
        with self._read_lock:  # the playback thread finishes its batch first
            item = self._peek()
            if item is None:
                response.success, response.message = False, "end of bag"
                return response
            self._pending = None
            with self._cond:
                self._publish_one(item)
                self._publish_clock(time.monotonic_ns() + self.clock_period_ns, item[1])
        response.success = True
        response.message = f"{item[0].topic} at {item[1]} ns"
        return response

    # -- console -------------------------------------------------------------------------
    def progress_line(self) -> str:
        with self._cond:
            state = "PAUSED " if self._paused else "RUNNING"
            pos = self._position_ns
            if self._thread.is_alive() and not self._paused:  # the schedule, up to the next
                pending = self._pending  # message (when behind: where playback stands)
                pos = max(pos, min(self._bag_now(time.monotonic_ns()), self.bag.end_ns,
                                   pending[1] if pending else pos))
        elapsed_s = (max(pos, self.bag.start_ns) - self.bag.start_ns) * 1e-9
        total_s = self.bag.duration_ns * 1e-9
        pct = 100.0 * elapsed_s / total_s if total_s > 0 else 100.0
        return (f"[{state}] bag time {elapsed_s:9.3f} / {total_s:.3f} s ({pct:5.1f} %)  "
                f"published {self.published}")

    def timing_summary(self) -> str:
        """Publish lateness (publish time - due time) p50/p99 of the timed messages."""
        if not self.lateness_ns:
            return "timing: no timed message"
        late_us = sorted(x * 1e-3 for x in self.lateness_ns)
        p50, p99 = (late_us[min(len(late_us) - 1, int(q * len(late_us)))] for q in (0.5, 0.99))
        return (f"timing: publish lateness p50 {p50:.0f} us, p99 {p99:.0f} us over "
                f"{len(late_us)} messages")

    def _print_progress(self) -> None:
        end = "\r" if sys.stderr.isatty() else "\n"
        print(self.progress_line(), end=end, file=sys.stderr, flush=True)


def _wait_for_subscribers(player: Player, executor, timeout_s: float,
                          stopped: threading.Event) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and rclpy.ok() and not stopped.is_set():
        if all(p.get_subscription_count() > 0 for p in player.publishers_by_topic.values()):
            return
        executor.spin_once(timeout_sec=0.05)
    if not stopped.is_set():
        player.get_logger().warning(f"not every topic matched within {timeout_s} s; "
                                    "playing anyway")


def run(args: argparse.Namespace, ros_args: Sequence[str] | None = None) -> int:
    from .recorder import make_executor

    # The playback thread must get the GIL back as soon as a message is due: hand it over
    # every 0.5 ms instead of Python's default 5 ms.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    # Our own SIGINT/SIGTERM handlers: stop playback first, then shut rclpy down, so that no
    # publish meets an invalid context (rclpy's handlers would shut it down under the thread).
    rclpy.init(args=list(ros_args) if ros_args is not None else None,
               signal_handler_options=SignalHandlerOptions.NO)
    stopped = threading.Event()
    player: Player | None = None

    def on_signal(signum: int, frame: object) -> None:
        stopped.set()
        if player is not None:
            player.request_stop()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    executor = make_executor("single")
    status, t0, wall_s, cpu0, cpu_s = 0, time.monotonic(), 0.0, time.process_time(), 0.0
    try:
        player = Player(
            args.bag, rate=args.rate, loop=args.loop, start_offset_s=args.start_offset,
            topics=args.topics, remap=parse_remaps(args.remap), clock_hz=args.clock,
            start_paused=args.start_paused, progress=not args.quiet,
            include_service_events=getattr(args, "include_service_events", False))
        executor.add_node(player)
        if player.skipped_service_events and not args.quiet:
            print(f"not playing service events on {', '.join(player.skipped_service_events)} "
                  "(--include-service-events plays them)", file=sys.stderr)
        if args.wait_for_subscribers > 0:
            _wait_for_subscribers(player, executor, args.wait_for_subscribers, stopped)
        if not stopped.is_set():
            t0, cpu0 = time.monotonic(), time.process_time()
            player.start()
            while rclpy.ok() and not player.finished.is_set() and not stopped.is_set():
                executor.spin_once(timeout_sec=0.05)
        wall_s, cpu_s = time.monotonic() - t0, time.process_time() - cpu0
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if player is not None:
            player.stop()
            if not args.quiet:
                print(("\n" if sys.stderr.isatty() else "") + player.progress_line(),
                      file=sys.stderr)
                print(player.timing_summary(), file=sys.stderr)
            if player.error is None and player.finished.is_set():
                rate = player.published / wall_s if wall_s > 0 else 0.0
                print(f"played {player.published} messages in {wall_s:.3f} s "
                      f"({rate:,.0f} msg/s; CPU {cpu_s:.3f} s)", file=sys.stderr)
            if player.error is not None:
                print(f"magbrake: error: {player.bag.path}: {player.error}", file=sys.stderr)
                status = 1
            player.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return status


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``magbrake_player`` (``ros2 run magbrake_sim magbrake_player``)."""
    return node_main("magbrake_player", __doc__, add_play_arguments, run, argv)


if __name__ == "__main__":
    sys.exit(main())
