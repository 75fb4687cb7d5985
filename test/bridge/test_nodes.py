"""Recorder and player nodes in processes of their own, on an isolated ROS domain."""
from __future__ import annotations

import re
import signal
import time

import pytest
from rosproc import MATCH_TIMEOUT_S, in_process_node, spin_until

from bridge_helpers import READINGS, readings
from rig_bridge.reader import open_bag
from rig_bridge.recover import recover
from rig_bridge.topics import INSTRUMENTS, SUPPLY_COMMAND
from rig_bridge.writer import BagWriter

pytestmark = pytest.mark.ros
HERE = __import__("pathlib").Path(__file__).parent


def _published(log: str) -> dict[str, int]:
    return {parts[1]: int(parts[2]) for line in log.splitlines()
            if (parts := line.split()) and parts[0] == "published"}


def test_recorder_keeps_every_message_at_full_rate_and_sigint_finalises(tmp_path, procs) -> None:
    out = tmp_path / "run"
    rec = procs.start("recorder", "-m", "magbrake_sim.cli", "bag", "record", "--out", str(out))
    procs.wait_for_line(rec, "recording every /magbrake/* topic")
    pub = procs.start("publisher", str(HERE / "rig_publisher.py"), "--count", "3000",
                      "--rate", "1000")
    assert pub.wait(MATCH_TIMEOUT_S + 30) == 0, procs.log(pub)
    assert procs.stop(rec, signal.SIGINT) == 0
    published = _published(procs.log(pub))
    assert published == {READINGS: 3000, SUPPLY_COMMAND.name: 300}
    with open_bag(out) as bag:
        topics = {t.name: t for t in bag.topics()}
        assert {name: t.count for name, t in topics.items()} == published
        offered = INSTRUMENTS.qos.reliability.upper()  # the rig's readings' QoS
        assert topics[READINGS].qos[0].reliability.name == offered  # as offered
        assert topics[SUPPLY_COMMAND.name].qos[0].reliability.name == "RELIABLE"
        seqs = [bag.deserialize(raw, c.msgtype).sequence
                for c, _, raw in bag.messages(topics=[READINGS])]
    assert seqs == list(range(3000))
    assert not (tmp_path / "run.partial").exists()


def test_killed_recorder_leaves_a_file_readable_up_to_the_bound(tmp_path, procs) -> None:
    out = tmp_path / "run"
    rec = procs.start("recorder", "-m", "rig_bridge.recorder", "--out", str(out))
    procs.wait_for_line(rec, "recording every /magbrake/* topic")
    pub = procs.start("publisher", str(HERE / "rig_publisher.py"), "--count", "4000")
    procs.wait_for_line(rec, f"recording {READINGS}")
    time.sleep(1.5)  # recording at 1 kHz for a while
    procs.send(rec, signal.SIGKILL)
    killed_ns = time.time_ns()
    rec.wait()
    procs.stop(pub)
    assert not out.exists() and (tmp_path / "run.partial").is_dir()
    report = recover(tmp_path / "run.partial")
    with open_bag(report.destination) as bag:
        stamps, seqs = [], []
        for c, t, raw in bag.messages(topics=[READINGS]):
            stamps.append(t)
            seqs.append(bag.deserialize(raw, c.msgtype).sequence)
    assert seqs == list(range(len(seqs))) and len(seqs) > 100  # a contiguous prefix
    # Documented bound: the last chunk period (0.1 s) plus the writer's drain period; the
    # margin absorbs the scheduling of a loaded machine, not a design allowance.
    bound_ns, margin_ns = 110_000_000, 400_000_000
    assert killed_ns - stamps[-1] <= bound_ns + margin_ns


@pytest.fixture
def small_bag(tmp_path, store):
    """300 readings every 10 ms (3 s) and a supply command every 100 ms."""
    path = tmp_path / "small"
    T = store.types
    with BagWriter(path, typestore=store) as bag:
        from rig_bridge.topics import INSTRUMENTS, bag_qos

        bag.add_topic(READINGS, INSTRUMENTS.type, qos=[bag_qos(INSTRUMENTS.qos)])
        bag.add_topic(SUPPLY_COMMAND.name, SUPPLY_COMMAND.type, qos=[bag_qos(SUPPLY_COMMAND.qos)])
        t0 = 1_700_000_000_000_000_000
        for k in range(300):
            t = t0 + k * 10_000_000
            bag.write_message(READINGS, t, readings(store, k, t))
            if k % 10 == 0:
                bag.write_message(SUPPLY_COMMAND.name, t, T[SUPPLY_COMMAND.type](
                    header=readings(store, k, t).header, supply_voltage_v=24.0))
    return path


class _Listener:
    """In-process node on the test's domain: counts readings and /clock, calls services."""

    def __init__(self, domain_id: int, topic: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        from magbrake_msgs.msg import InstrumentReadings

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("listener", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.seqs: list[int] = []
        self.clock_ns: list[int] = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(InstrumentReadings, topic,
                                      lambda m: self.seqs.append(m.sequence), qos)
        self.node.create_subscription(
            Clock, "/clock", lambda m: self.clock_ns.append(m.clock.sec * 10**9 + m.clock.nanosec),
            QoSProfile(depth=100))
        self.topic = topic

    def call(self, service: str) -> tuple[bool, str]:
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        spin_until(self.executor, client.service_is_ready, what=f"service {service}")
        future = client.call_async(Trigger.Request())
        spin_until(self.executor, future.done, what=f"answer of {service}")
        self.node.destroy_client(client)
        return future.result().success, future.result().message

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def listener_factory(domain_id):
    made: list[_Listener] = []

    def make(topic: str) -> _Listener:
        made.append(_Listener(domain_id, topic))
        return made[-1]

    yield make
    for listener in made:
        listener.close()


def test_player_services_remap_qos_and_clock(small_bag, procs, listener_factory) -> None:
    remapped = "/replay/readings"
    listener = listener_factory(remapped)
    player = procs.start("player", "-m", "magbrake_sim.cli", "bag", "play", str(small_bag),
                         "--start-paused", "--remap", f"{READINGS}:={remapped}", "--rate", "2")
    spin_until(listener.executor, lambda: listener.node.count_publishers(remapped) > 0
               and listener.node.count_publishers(SUPPLY_COMMAND.name) > 0,
               what="player's publishers")
    infos = listener.node.get_publishers_info_by_topic(remapped)
    recorded = INSTRUMENTS.qos.reliability.upper()  # what small_bag was written with
    assert infos[0].qos_profile.reliability.name == recorded  # QoS as recorded
    cmd_infos = listener.node.get_publishers_info_by_topic(SUPPLY_COMMAND.name)
    assert cmd_infos[0].qos_profile.reliability.name == "RELIABLE"
    spin_until(listener.executor, lambda: listener.node.count_subscribers(remapped) > 0,
               what="matching")
    listener.spin_for(0.5)  # let the match reach the player's side too
    # The first message at the bag's start is a reading, then the command at the same time.
    assert listener.call("/magbrake_player/play_next") == (
        True, f"{READINGS} at 1700000000000000000 ns")
    assert listener.call("/magbrake_player/play_next")[0]
    assert listener.call("/magbrake_player/play_next")[0]
    spin_until(listener.executor, lambda: len(listener.seqs) == 2, what="two stepped readings")
    assert listener.seqs == [0, 1]
    assert listener.call("/magbrake_player/pause") == (False, "already paused")
    assert listener.call("/magbrake_player/resume") == (True, "resumed")
    spin_until(listener.executor, lambda: len(listener.seqs) >= 50, what="50 readings")
    assert listener.call("/magbrake_player/pause") == (True, "paused")
    listener.spin_for(0.3)
    held = len(listener.seqs)
    listener.spin_for(0.5)
    assert len(listener.seqs) == held  # nothing published while paused
    ok, what = listener.call("/magbrake_player/play_next")
    assert ok and what.startswith("/magbrake/")
    assert listener.call("/magbrake_player/toggle_paused") == (True, "resumed")
    player.wait(MATCH_TIMEOUT_S)  # exits by itself at the end of the bag
    assert player.returncode == 0
    # The readings published while the listener was blocked in wait() are queued for it (depth
    # 1000): take them with a deadline, not a fixed spin (a loaded machine needs longer).
    spin_until(listener.executor, lambda: len(set(listener.seqs)) >= 300, what="every reading")
    listener.spin_for(0.3)
    assert sorted(listener.seqs) == list(range(300))  # every reading, none twice
    assert len(listener.seqs) == 300
    t0 = 1_700_000_000_000_000_000
    assert listener.clock_ns and all(t0 <= c <= t0 + 2_990_000_000 for c in listener.clock_ns)
    assert listener.clock_ns == sorted(listener.clock_ns)  # bag time never goes back
    assert "[RUNNING] bag time     2.990 / 2.990 s (100.0 %)  published 330" in procs.log(player)


def test_player_offset_selection_and_loop(small_bag, procs, listener_factory) -> None:
    listener = listener_factory(READINGS)
    player = procs.start("player", "-m", "rig_bridge.player", str(small_bag), "--loop",
                         "--start-offset", "2.0", "--topics", READINGS, "--rate", "4",
                         "--wait-for-subscribers", str(MATCH_TIMEOUT_S), "--quiet")
    spin_until(listener.executor, lambda: len(listener.seqs) >= 250, what="two passes")
    assert procs.stop(player, signal.SIGINT) == 0
    assert listener.node.count_publishers(SUPPLY_COMMAND.name) == 0  # not selected
    first_pass = listener.seqs[:100]
    assert first_pass == list(range(200, 300))  # offset 2.0 s: readings 200..299
    assert listener.seqs[100:200] == list(range(200, 300))  # and again, looped


def test_player_refuses_a_bad_bag_with_a_message(tmp_path, procs) -> None:
    (tmp_path / "nobag").mkdir()
    player = procs.start("player", "-m", "magbrake_sim.cli", "bag", "play", str(tmp_path / "nobag"))
    assert player.wait(MATCH_TIMEOUT_S) == 1
    assert f"magbrake: error: {tmp_path / 'nobag'}: metadata.yaml is missing" in procs.log(player)


def test_player_plays_a_sqlite3_bag_of_another_tool(tmp_path, procs, domain_id, store) -> None:
    from rosbags.rosbag2 import StoragePlugin
    from std_msgs.msg import String

    from bridge_helpers import write_other_tool_bag

    bag = write_other_tool_bag(tmp_path / "other", store, storage=StoragePlugin.SQLITE3, count=5)
    with in_process_node(domain_id, "sqlite_listener") as (node, executor):
        got: list[str] = []
        node.create_subscription(String, "/chatter", lambda m: got.append(m.data), 10)
        player = procs.start("player", "-m", "rig_bridge.player", str(bag), "--quiet",
                             "--wait-for-subscribers", str(MATCH_TIMEOUT_S))
        spin_until(executor, lambda: len(got) == 5, what="five strings")
        assert player.wait(MATCH_TIMEOUT_S) == 0
    assert got == [f"hello {k}" for k in range(5)]


def test_live_comparison_of_replayed_and_simulated_readings(tmp_path, procs, domain_id,
                                                            store) -> None:
    import json

    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from magbrake_msgs.msg import InstrumentReadings

    out = tmp_path / "live"
    live = procs.start("live", "-m", "magbrake_sim.cli", "validate", "--live", "--out", str(out),
                       "--label", "emulated", "--no-plots")
    with in_process_node(domain_id, "feeder") as (node, executor):
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        measured = node.create_publisher(InstrumentReadings, "/magbrake/recorded/readings", qos)
        simulated = node.create_publisher(InstrumentReadings, READINGS, qos)
        spin_until(executor, lambda: measured.get_subscription_count() > 0
                   and simulated.get_subscription_count() > 0, what="live node matched")
        offset_a = 0.5  # [A] the "model" reads this much more than the "measurement"

        def publish(k: int) -> None:
            for pub, extra, t0 in ((measured, 0.0, 1_700_000_000), (simulated, offset_a, 0)):
                msg = InstrumentReadings()
                msg.header.stamp.sec, msg.header.stamp.nanosec = t0 + k // 1000, (k % 1000) * 10**6
                msg.ammeter_current_a = 40.0 + 0.01 * k + extra
                msg.supply_voltage_v = 24.0
                msg.load_cell_force_n = [float(k)] * 2
                msg.displacement_m = [0.0] * 2
                pub.publish(msg)

        # Each stream's time origin is its first reading, and best effort may drop the first
        # ones while discovery is still asymmetric (the live node not yet knowing our writers):
        # repeat sample 0 until the live node reports readings on both topics (repeats of one
        # sample change no metric), then the rest; later drops are harmless (linear series).
        deadline = time.monotonic() + 60.0
        while not re.search(r"measured [1-9]\d*, simulated [1-9]", procs.log(live)):
            assert time.monotonic() < deadline, procs.log(live)
            publish(0)
            time.sleep(0.05)
        for k in range(1, 300):
            publish(k)
            time.sleep(0.001)
        procs.wait_for_line(live, "ammeter RMSE so far")
        time.sleep(1.5)  # let the tail arrive; best effort may drop a sample, RMSE stays exact
        assert procs.stop(live, signal.SIGINT) == 0, procs.log(live)
    metrics = json.loads((out / "metrics.json").read_text())
    cur = metrics["models"]["emulated"]["channels"]["ammeter_current"]
    assert metrics["drive"] == "live" and metrics["pads"] == 2
    assert cur["rmse"] == pytest.approx(offset_a, abs=1e-9)
    emulated = metrics["models"]["emulated"]["channels"]
    assert emulated["load_cell_force_pad1"]["rmse"] == pytest.approx(0.0, abs=1e-9)
