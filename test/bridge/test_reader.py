"""Reading bags of the recorder and of other tools, and every kind of bad bag."""
from __future__ import annotations

import pytest
from rosbags.rosbag2 import StoragePlugin

from bridge_helpers import READINGS, write_other_tool_bag, write_readings_bag
from magbrake_sim.cli import main
from rig_bridge.errors import BagError, BagTypeError
from rig_bridge.info import bag_info
from rig_bridge.reader import open_bag
from rig_bridge.topics import RIG_TOPIC_TYPES
from rig_bridge.writer import BagWriter


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_bags_of_other_tools_are_read(tmp_path, store, storage) -> None:
    path = write_other_tool_bag(tmp_path / "other", store, storage=storage, count=5)
    info = bag_info(path)
    assert info.storage == storage.name.lower()
    assert [(t.name, t.msgtype, t.count) for t in info.topics] == [
        ("/chatter", "std_msgs/msg/String", 5)]
    assert info.topics[0].rate_hz == pytest.approx(10.0)  # 5 messages over 0.4 s
    assert info.duration_s == pytest.approx(0.4)


def test_info_command_reports_topics_counts_rates(tmp_path, store, capsys) -> None:
    path = write_readings_bag(tmp_path / "bag", store, 1001, period_ns=1_000_000)
    assert main(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "Messages:     1001" in out and "Duration:     1.000000 s" in out
    assert f"{READINGS}  magbrake_msgs/msg/InstrumentReadings  count=1001  rate=1000.000 Hz" in out


def test_truncated_mcap_is_named(tmp_path, store) -> None:
    path = write_readings_bag(tmp_path / "bag", store, 200)
    mcap = path / "bag.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-200])
    with pytest.raises(BagError, match=r"bag\.mcap: cannot open the bag: .*truncated or corrupt"):
        open_bag(path)


def test_corrupt_mcap_is_named(tmp_path, store) -> None:
    path = write_readings_bag(tmp_path / "bag", store, 10)
    (path / "bag.mcap").write_bytes(b"this is not an MCAP file at all" * 4)
    with pytest.raises(BagError, match=r"bag\.mcap: cannot open the bag: File magic is invalid"):
        open_bag(path)


def test_folder_without_metadata(tmp_path) -> None:
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "readme.txt").write_text("hi")
    with pytest.raises(BagError, match=r"notabag: metadata.yaml is missing: not a bag"):
        open_bag(tmp_path / "notabag")


def test_killed_recording_points_at_recover(tmp_path, store) -> None:
    bag = BagWriter(tmp_path / "run", typestore=store).open()
    bag.add_topic("/x", "std_msgs/msg/Float64")
    with pytest.raises(BagError, match=r"run\.partial: metadata.yaml is missing: an unfinished "
                                       r"recording .*magbrake bag recover"):
        open_bag(tmp_path / "run.partial")
    bag.abort()


def test_unknown_type_without_definition(tmp_path, store) -> None:
    # Bags of older ros2 bag versions carry no message definitions: the type must be known.
    import sqlite3

    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    other = get_typestore(Stores.ROS2_KILTED)
    other.register(get_types_from_msg("float64 value", "foo_msgs/msg/Bar"))
    with Writer(tmp_path / "foo", version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conn = w.add_connection("/foo", "foo_msgs/msg/Bar", typestore=other)
        msg = other.types["foo_msgs/msg/Bar"](value=1.0)
        w.write(conn, 1, other.serialize_cdr(msg, "foo_msgs/msg/Bar"))
    with sqlite3.connect(tmp_path / "foo" / "foo.db3") as db:
        db.execute("DELETE FROM message_definitions")
    with pytest.raises(BagTypeError,
                       match=r"foo: topic /foo has unknown message type 'foo_msgs/msg/Bar'"):
        open_bag(tmp_path / "foo")


def test_wrong_type_on_a_rig_topic(tmp_path, store) -> None:
    path = write_other_tool_bag(tmp_path / "wrong", store, storage=StoragePlugin.MCAP,
                                topic=READINGS)
    with pytest.raises(BagTypeError, match=rf"wrong: topic {READINGS} carries std_msgs/msg/String, "
                                           r"expected magbrake_msgs/msg/InstrumentReadings"):
        open_bag(path, expected_types=RIG_TOPIC_TYPES)


def test_empty_bag(tmp_path, store, capsys) -> None:
    with BagWriter(tmp_path / "empty", typestore=store) as bag:
        bag.add_topic(READINGS, "magbrake_msgs/msg/InstrumentReadings")
    with pytest.raises(BagError, match=r"empty: the bag holds no messages"):
        open_bag(tmp_path / "empty")  # nothing to validate or play
    assert main(["bag", "info", str(tmp_path / "empty")]) == 0  # but info shows it as empty
    out = capsys.readouterr().out
    assert "Messages:     0 (the bag is empty)" in out
    assert f"{READINGS}  magbrake_msgs/msg/InstrumentReadings  count=0" in out


def test_missing_bag_exits_non_zero(tmp_path, capsys) -> None:
    assert main(["bag", "info", str(tmp_path / "nope")]) == 1
    assert f"{tmp_path / 'nope'}: no such bag" in capsys.readouterr().err
