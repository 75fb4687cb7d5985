"""The player's robustness: a user's stop, a failure mid-bag, services while behind schedule,
complete reliable topics, bags of other tools (split, service events). The player runs in a
process of its own on the test's isolated ROS domain."""
from __future__ import annotations

import re
import signal
import time
from pathlib import Path

import pytest
from rosproc import MATCH_TIMEOUT_S, Processes, in_process_node, spin_until

from bridge_helpers import READINGS
from rig_bridge.topics import bag_qos
from rig_bridge.writer import BagWriter
from test_foreign_bags import (
    EVENT,
    QOS_V4,
    STRING,
    _edit_metadata,
    _reading_bytes,
    as_version,
    write_mcap,
    write_split,
    write_talker,
)

pytestmark = pytest.mark.ros
FLOAT = "std_msgs/msg/Float64"
TOPIC = "/bench/samples"


def float_bag(path: Path, store, count: int, *, period_ns: int, qos) -> Path:
    """``count`` Float64 (data = index) on TOPIC every ``period_ns``, offered with ``qos``."""
    with BagWriter(path, typestore=store) as bag:
        bag.add_topic(TOPIC, FLOAT, qos=[bag_qos(qos)])
        for k in range(count):
            bag.write(TOPIC, 1_000_000_000 + k * period_ns,
                      store.serialize_cdr(store.types[FLOAT](data=float(k)), FLOAT))
    return path


def _play(procs: Processes, bag: Path, *args: str, name: str = "player"):
    return procs.start(name, "-m", "magbrake_sim.cli", "bag", "play", str(bag), *args)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_user_stop_exits_0_without_traceback(tmp_path, store, procs, domain_id, sig) -> None:
    from magbrake_sim.nodes.topics import SENSOR_DATA

    # 100 kHz for 3 s, played at rate 0.5: the stop arrives while the player is publishing.
    count = 300_000
    bag = float_bag(tmp_path / "bag", store, count, period_ns=10_000, qos=SENSOR_DATA)
    with in_process_node(domain_id, "stop_watcher") as (node, executor):
        player = _play(procs, bag, "--rate", "0.5")
        spin_until(executor, lambda: node.count_publishers(TOPIC) > 0, what="the player")
        time.sleep(1.5)
        assert procs.stop(player, sig) == 0
    log = procs.log(player)
    assert "Traceback" not in log and "RCLError" not in log, log
    published = int(log.split("published ")[-1].split()[0])
    assert 0 < published < count  # stopped in the middle of the bag


def test_a_failure_mid_bag_exits_1_and_says_how_far_it_got(tmp_path, store, procs) -> None:
    from mcap.reader import make_reader

    path = write_mcap(tmp_path / "bad", [(READINGS, "", "", b"", _reading_bytes(store, 300))],
                      topics_meta=[(READINGS, "magbrake_msgs/msg/InstrumentReadings")])
    mcap = path / "bag_0.mcap"
    with mcap.open("rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    assert len(chunks) > 10
    damaged = chunks[len(chunks) // 2]
    data = bytearray(mcap.read_bytes())
    start = damaged.chunk_start_offset + damaged.chunk_length - 200  # inside compressed records
    data[start:start + 100] = b"\xff" * 100
    mcap.write_bytes(bytes(data))
    player = _play(procs, path, "--rate", "100")
    assert player.wait(MATCH_TIMEOUT_S) == 1
    log = procs.log(player)
    assert "Traceback" not in log, log
    assert f"magbrake: error: {path}: playback failed after " in log
    published = int(log.split("playback failed after ")[1].split()[0])
    assert 0 < published < 300 and "of 300 messages: " in log
    assert "cannot be read" in log  # names the damaged chunk


def test_services_answer_while_behind_schedule_and_the_rate_is_reported(
        tmp_path, store, procs, domain_id) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64
    from std_srvs.srv import Trigger

    from magbrake_sim.nodes.topics import SENSOR_DATA

    # 400 000 messages in 4 s of bag time, at rate 100: 10 M msg/s asked, far beyond reach.
    bag = float_bag(tmp_path / "big", store, 400_000, period_ns=10_000, qos=SENSOR_DATA)
    with in_process_node(domain_id, "behind_listener") as (node, executor):
        got: list[float] = []
        node.create_subscription(Float64, TOPIC, lambda m: got.append(m.data),
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        player = _play(procs, bag, "--rate", "100", "--clock", "0", "--wait-for-subscribers",
                       str(MATCH_TIMEOUT_S))
        spin_until(executor, lambda: len(got) > 100, what="playback under way")
        client = node.create_client(Trigger, "/magbrake_player/pause")
        spin_until(executor, client.service_is_ready, what="pause service")
        asked = time.monotonic()
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, timeout_s=5.0, what="answer while behind schedule")
        assert future.result().success and time.monotonic() - asked < 5.0
        end = time.monotonic() + 0.3
        while time.monotonic() < end:  # drain what was in flight
            executor.spin_once(timeout_sec=0.01)
        held = len(got)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        assert len(got) == held  # paused
        resume = node.create_client(Trigger, "/magbrake_player/resume")
        spin_until(executor, resume.service_is_ready, what="resume service")
        future = resume.call_async(Trigger.Request())
        spin_until(executor, future.done, timeout_s=5.0, what="resume answer")
        procs.wait_for_line(player, "cannot keep rate 100: playing at rate")
        assert procs.stop(player, signal.SIGINT) == 0


def test_reliable_topic_arrives_complete_when_played_faster_than_taken(
        tmp_path, store, procs, domain_id) -> None:
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64

    from magbrake_sim.nodes.topics import RELIABLE_COMMAND

    count = 5000  # recorded at 100 kHz, played at rate 10: far faster than a Python callback
    bag = float_bag(tmp_path / "rel", store, count, period_ns=10_000, qos=RELIABLE_COMMAND)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node("reliable_listener", context=ctx)
        executor = EventsExecutor(context=ctx)
        executor.add_node(node)
        got: list[float] = []
        # Keep all, as a recorder subscribes (a keep-last reader drops on its own side).
        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(Float64, TOPIC, lambda m: got.append(m.data), qos)
        player = _play(procs, bag, "--rate", "10", "--clock", "0", "--wait-for-subscribers",
                       str(MATCH_TIMEOUT_S))
        deadline = time.monotonic() + 120
        while len(got) < count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert player.wait(MATCH_TIMEOUT_S) == 0, procs.log(player)
        executor.shutdown()
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    assert got == [float(k) for k in range(count)]  # all of them, in order


def test_split_bag_plays_every_message_from_the_first(tmp_path, store, procs,
                                                      domain_id) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    bag = write_split(tmp_path / "wbag", store)
    with in_process_node(domain_id, "split_listener") as (node, executor):
        got: dict[str, list[str]] = {"AAA": [], "BBB": []}
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, seen in got.items():
            node.create_subscription(String, topic, lambda m, s=seen: s.append(m.data), qos)
        player = _play(procs, bag, "--wait-for-subscribers", str(MATCH_TIMEOUT_S))
        spin_until(executor, lambda: sum(map(len, got.values())) == 120, what="120 strings")
        assert player.wait(MATCH_TIMEOUT_S) == 0
    # Message i of file k is at 1000 + 3 i + k ns; topics alternate with i.
    assert got["AAA"] == [f"{k}-{i}" for i in range(0, 40, 2) for k in range(3)]
    assert len(got["BBB"]) == 60


@pytest.mark.parametrize("storage", ["MCAP", "SQLITE3"])
def test_a_version_4_bag_with_foreign_qos_strings_plays_every_message(
        tmp_path, store, procs, domain_id, storage) -> None:
    from rcl_interfaces.msg import Log
    from rosbags.rosbag2 import StoragePlugin
    from std_msgs.msg import String

    bag = write_talker(tmp_path / "talker", store, StoragePlugin[storage])
    _edit_metadata(bag, lambda info: as_version(info, 4, QOS_V4))
    with in_process_node(domain_id, "talker_listener") as (node, executor):
        got: list[str] = []
        node.create_subscription(String, "/topic", lambda m: got.append(m.data), 10)
        node.create_subscription(Log, "/rosout", lambda m: None, 10)  # so that both match
        player = _play(procs, bag, "--rate", "20", "--wait-for-subscribers",
                       str(MATCH_TIMEOUT_S))
        spin_until(executor, lambda: len(got) == 10, what="ten strings")
        assert player.wait(MATCH_TIMEOUT_S) == 0
    assert got == [f"Hello {k}" for k in range(10)]
    assert "played 20 messages" in procs.log(player)  # /topic and /rosout


@pytest.mark.parametrize("include", [False, True])
def test_service_events_are_played_only_when_asked(tmp_path, store, procs, domain_id,
                                                   include) -> None:
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    from std_srvs.srv import Trigger_Event

    event = serialize_message(Trigger_Event())
    path = write_mcap(
        tmp_path / "svc",
        [("/chatter", STRING, "ros2msg", b"string data",
          [store.serialize_cdr(store.types[STRING](data=f"hi {k}"), STRING) for k in range(3)]),
         (EVENT, "std_srvs/srv/Trigger_Event", "ros2msg", b"---\nbool success\n", [event] * 4)],
        topics_meta=[("/chatter", STRING), (EVENT, "std_srvs/srv/Trigger_Event")])
    with in_process_node(domain_id, "svc_listener") as (node, executor):
        chatter: list[str] = []
        events: list[object] = []
        node.create_subscription(String, "/chatter", lambda m: chatter.append(m.data), 10)
        node.create_subscription(Trigger_Event, EVENT, events.append, 10)
        args = ["--include-service-events"] if include else []
        player = _play(procs, path, "--start-paused", *args)
        spin_until(executor, lambda: node.count_publishers("/chatter") > 0, what="publisher")
        if include:  # discovered in its own time, like the /chatter publisher
            spin_until(executor, lambda: node.count_publishers(EVENT) == 1,
                       what="the service-event publisher")
        spin_until(executor, lambda: node.count_subscribers("/chatter") > 0, what="matching")
        from std_srvs.srv import Trigger

        client = node.create_client(Trigger, "/magbrake_player/resume")
        spin_until(executor, client.service_is_ready, what="resume service")
        time.sleep(0.5)  # discovery reaches the player's side too
        future = client.call_async(Trigger.Request())
        spin_until(executor, future.done, what="resume answer")
        spin_until(executor, lambda: len(chatter) == 3 and len(events) == (4 if include else 0),
                   what="the played messages")
        if not include:  # by now every publisher the player made at start-up is discovered
            assert node.count_publishers(EVENT) == 0
        assert player.wait(MATCH_TIMEOUT_S) == 0
    log = procs.log(player)
    assert ("not playing service events on " + EVENT in log) is not include
    assert "Traceback" not in log


def test_offered_qos_suits_every_recorded_publisher() -> None:
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from rig_bridge.qos import to_rclpy_qos
    from rig_bridge.reader import _parse_qos
    from test_foreign_bags import QOS_TWO, QOS_V4

    one = to_rclpy_qos(_parse_qos(QOS_V4, "test"))  # reliable, volatile, depth 0 (unsaid)
    assert (one.reliability, one.durability, one.depth) == (
        ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)
    # A reliable and a best-effort publisher: their subscribers accepted best effort.
    two = to_rclpy_qos(_parse_qos(QOS_TWO, "test"))
    assert (two.reliability, two.durability, two.depth) == (
        ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.TRANSIENT_LOCAL, 2)


_STALLED_SUBSCRIBER = """
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node("stalled_subscriber")
node.create_subscription(Float64, %r, lambda m: None,
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
print("subscribed", flush=True)
rclpy.spin(node)
"""


def test_a_stop_ends_the_wait_for_a_stalled_reliable_subscriber(tmp_path, store, procs) -> None:
    from magbrake_sim.nodes.topics import RELIABLE_COMMAND

    bag = float_bag(tmp_path / "rel", store, 200_000, period_ns=10_000, qos=RELIABLE_COMMAND)
    sub = procs.start("subscriber", "-c", _STALLED_SUBSCRIBER % TOPIC)
    procs.wait_for_line(sub, "subscribed")
    player = _play(procs, bag, "--rate", "10", "--clock", "0", "--wait-for-subscribers",
                   str(MATCH_TIMEOUT_S))
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while not re.search(r"published [1-9]", procs.log(player)):  # matched and playing
        assert time.monotonic() < deadline and player.poll() is None, procs.log(player)
        time.sleep(0.05)
    procs.send(sub, signal.SIGSTOP)  # it acknowledges nothing any more
    try:
        procs.wait_for_line(player, "waiting for its subscribers' acknowledgements")
        asked = time.monotonic()
        assert procs.stop(player, signal.SIGINT) == 0
        # At once, not when DDS gives the stalled participant up (its lease, 20 s by default).
        assert time.monotonic() - asked < 5.0
    finally:
        procs.send(sub, signal.SIGCONT)
    log = procs.log(player)
    assert "Traceback" not in log
    assert int(log.split("published ")[-1].split()[0]) < 200_000
