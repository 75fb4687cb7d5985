"""Bags the project did not write: equivalents of rosbag2's own test bags (its
``rosbag2_py/test/resources``, ``rosbag2_tests/resources``, ``rosbag2_transport/test/resources``),
written here with rosbags' and the mcap library's writers, with metadata.yaml edited the way
the other ``ros2 bag`` versions write it (versions 4-9, QoS strings that differ from the
channels', several profiles or none, a split bag whose ``starting_time`` is not its first
message, file and message compression, zstd and lz4 chunks, channels without schema, service
events). Each bag is read in full and its per-topic counts compared with the storage's own,
counted by an independent reader (the mcap library, or SQL on the sqlite3 file)."""
from __future__ import annotations

import re
import shutil
import sqlite3
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

from bridge_helpers import READINGS, READINGS_TYPE, readings
from magbrake_sim.cli import main
from rig_bridge.errors import BagError, BagTypeError
from rig_bridge.info import bag_info
from rig_bridge.reader import open_bag
from rig_bridge.recover import recover

STRING = "std_msgs/msg/String"
LOG = "rcl_interfaces/msg/Log"
TIME0_NS = 1_585_866_235_112_411_371  # talker's first message
# Offered QoS as Foxy/Galactic's ros2 bag wrote it (talker, v4): numeric enums, deadline 0.
QOS_V4 = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n"
          "    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
          "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
          "  avoid_ros_namespace_conventions: false")
# Two publishers' profiles with "infinite" durations (convert_a, v5).
_INF = "    sec: 9223372036\n    nsec: 854775807\n"
QOS_TWO = "".join(
    f"- history: 1\n  depth: {d}\n  reliability: {r}\n  durability: 1\n  deadline:\n{_INF}"
    f"  lifespan:\n{_INF}  liveliness: 1\n  liveliness_lease_duration:\n{_INF}"
    "  avoid_ros_namespace_conventions: false\n" for d, r in ((1, 1), (2, 2)))
# Keys each metadata version has beyond version 4's.
_NEWER_KEYS = {5: ["files"], 6: ["custom_data"], 8: ["ros_distro"]}


def _edit_metadata(path: Path, edit) -> None:
    meta_path = path / "metadata.yaml"
    doc = yaml.safe_load(meta_path.read_text())
    edit(doc["rosbag2_bagfile_information"])
    meta_path.write_text(yaml.safe_dump(doc))


def as_version(info: dict, version: int, qos: str) -> None:
    """metadata.yaml as ``ros2 bag`` of metadata ``version`` wrote it, with ``qos``."""
    info["version"] = version
    for since, keys in _NEWER_KEYS.items():
        if version < since:
            for key in keys:
                info.pop(key, None)
    for topic in info["topics_with_message_count"]:
        topic["topic_metadata"]["offered_qos_profiles"] = qos
        if version < 7:
            topic["topic_metadata"].pop("type_description_hash", None)


def write_talker(path: Path, store, storage: StoragePlugin, **writer_kw) -> Path:
    """talker's topics: 10 strings, 10 log lines, and /parameter_events listed with none."""
    w = Writer(path, version=9, storage_plugin=storage)
    for mode_fmt in writer_kw.get("compression", ()):
        w.set_compression(*mode_fmt)
    with w:
        topic = w.add_connection("/topic", STRING, typestore=store)
        rosout = w.add_connection("/rosout", LOG, typestore=store)
        w.add_connection("/parameter_events", "rcl_interfaces/msg/ParameterEvent",
                         typestore=store)
        for k in range(10):
            t = TIME0_NS + k * 500_000_000
            w.write(topic, t, store.serialize_cdr(store.types[STRING](data=f"Hello {k}"), STRING))
            log = store.types[LOG](
                stamp=store.types["builtin_interfaces/msg/Time"](sec=t // 10**9,
                                                                 nanosec=t % 10**9),
                level=20, name="talker", msg=f"Publishing {k}", file="f.py", function="f",
                line=k)
            w.write(rosout, t + 1000, store.serialize_cdr(log, LOG))
    return path


def storage_counts(path: Path) -> dict[str, int]:
    """Per-topic message counts of the storage files, counted by an independent reader."""
    counts: dict[str, int] = {}
    for f in sorted(path.iterdir()):
        if f.suffix == ".mcap":
            with f.open("rb") as stream:
                for _, channel, _ in make_reader(stream).iter_messages():
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
        elif f.suffix == ".db3":
            with sqlite3.connect(f) as db:
                for name, n in db.execute("SELECT topics.name, COUNT(*) FROM messages JOIN "
                                          "topics ON topics.id = messages.topic_id GROUP BY "
                                          "topics.name"):
                    counts[name] = counts.get(name, 0) + n
    return counts


def read_counts(path: Path) -> tuple[dict[str, int], list[int]]:
    counts: dict[str, int] = {}
    times = []
    with open_bag(path, decode=False) as bag:
        for conn, t, _ in bag.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            times.append(t)
    return counts, times


def info_counts(path: Path) -> dict[str, int]:
    return {t.name: t.count for t in bag_info(path).topics if t.count}


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
@pytest.mark.parametrize("version,qos", [(4, QOS_V4), (5, QOS_TWO), (6, ""), (7, QOS_V4),
                                         (8, QOS_TWO), (9, None)])
def test_every_message_of_other_versions_and_qos_strings(tmp_path, store, storage, version,
                                                         qos) -> None:
    path = write_talker(tmp_path / "talker", store, storage)
    if qos is not None:
        _edit_metadata(path, lambda info: as_version(info, version, qos))
    own = storage_counts(path)
    assert own == {"/topic": 10, "/rosout": 10}
    counts, times = read_counts(path)
    assert counts == own  # every message, none twice
    assert times == sorted(times)
    assert info_counts(path) == own
    info = bag_info(path)
    assert info.metadata_version == version
    assert [t.name for t in info.topics if not t.count] == ["/parameter_events"]  # listed
    with open_bag(path) as bag:  # decoded with the Kilted types
        strings = [bag.deserialize(raw, c.msgtype).data
                   for c, _, raw in bag.messages(topics=["/topic"])]
    assert strings == [f"Hello {k}" for k in range(10)]


def write_split(path: Path, store, *, files: int = 3, per_file: int = 40) -> Path:
    """A split bag like rosbag2's ``wbag``: several MCAP files whose messages interleave in
    time, and a metadata.yaml whose ``starting_time`` is later than the first message."""
    parts = []
    for k in range(files):
        part = tmp = path.parent / f"part{k}"
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = [w.add_connection(name, STRING, typestore=store) for name in ("AAA", "BBB")]
            for i in range(per_file):
                msg = store.types[STRING](data=f"{k}-{i}")
                w.write(conns[i % 2], 1000 + files * i + k, store.serialize_cdr(msg, STRING))
        parts.append(part)
    path.mkdir()
    meta = yaml.safe_load((parts[0] / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    names = [f"{path.name}_{k}.mcap" for k in range(files)]
    for k, part in enumerate(parts):
        shutil.move(next(part.glob("*.mcap")), path / names[k])
        shutil.rmtree(part)
    info["relative_file_paths"] = names
    info["files"] = [{"path": n, "message_count": per_file} for n in names]
    info["message_count"] = files * per_file
    info["starting_time"]["nanoseconds_since_epoch"] = 1000 + per_file  # not the first message
    for t in info["topics_with_message_count"]:
        t["message_count"] = files * per_file // 2
    as_version(info, 4, "")
    (path / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return path


def test_split_bag_is_read_from_its_first_message_in_time_order(tmp_path, store, capsys) -> None:
    path = write_split(tmp_path / "wbag", store)
    counts, times = read_counts(path)
    assert counts == storage_counts(path) == {"AAA": 60, "BBB": 60}
    assert times == sorted(times) and times[0] == 1000  # before metadata's starting_time
    with open_bag(path, decode=False) as bag:
        assert bag.start_ns == 1000 and len(bag.files) == 3
    assert main(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "Storage:      mcap, 3 files (split)" in out and "Start:        1000 ns" in out


def test_split_bag_without_metadata_is_not_sent_to_recover(tmp_path, store) -> None:
    path = write_split(tmp_path / "wbag", store)
    (path / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="metadata.yaml is missing: not a bag") as err:
        open_bag(path)
    assert "recover" not in str(err.value)
    with pytest.raises(BagError, match=r"3 MCAP files \(a split bag\); recover rebuilds one"):
        recover(path)


@pytest.mark.parametrize("storage,suffix", [(StoragePlugin.MCAP, ".mcap.zstd"),
                                            (StoragePlugin.SQLITE3, ".db3.zstd")])
@pytest.mark.parametrize("mode", ["file", "message"])
def test_compressed_bags(tmp_path, store, storage, suffix, mode, capsys) -> None:
    path = write_talker(tmp_path / "zbag", store, storage,
                        compression=[(CompressionMode[mode.upper()], CompressionFormat.ZSTD)])
    if mode == "file":
        assert [p.name for p in path.iterdir() if p.name.endswith(suffix)] == [f"zbag{suffix}"]
    counts, _ = read_counts(path)
    assert counts == {"/topic": 10, "/rosout": 10}
    with open_bag(path) as bag:
        assert [bag.deserialize(raw, c.msgtype).data for c, _, raw in
                bag.messages(topics=["/topic"])] == [f"Hello {k}" for k in range(10)]
    assert main(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"Storage:      {storage.name.lower()}\n" in out  # the real storage
    assert f"Compression:  zstd ({mode})" in out


def write_mcap(path: Path, channels: list[tuple[str, str, str, bytes, list[bytes]]], *,
               topics_meta: list[tuple[str, str]], compression: str = "zstd",
               chunk_size: int = 2048, index: str = "ALL") -> Path:
    """A bag folder around an MCAP file written with the mcap library: ``channels`` are
    (topic, schema name or "" for none, schema encoding, schema text, messages); metadata.yaml lists
    ``topics_meta`` (topic, type)."""
    from mcap.writer import CompressionType, IndexType
    from mcap.writer import Writer as McapWriter

    path.mkdir()
    counts: dict[str, int] = {}
    with (path / "bag_0.mcap").open("wb") as f:
        w = McapWriter(f, chunk_size=chunk_size, compression=CompressionType[compression.upper()],
                       index_types=IndexType[index])
        w.start(profile="ros2")
        ids = []
        for topic, schema_name, encoding, schema_text, _ in channels:
            sid = w.register_schema(schema_name, encoding, schema_text) if schema_name else 0
            ids.append(w.register_channel(topic, "cdr", sid))
        for cid, (topic, *_, msgs) in zip(ids, channels, strict=True):
            for k, data in enumerate(msgs):
                w.add_message(cid, log_time=1_000_000 * (k + 1), data=data,
                              publish_time=1_000_000 * (k + 1))
            counts[topic] = len(msgs)
        w.finish()
    meta = {"rosbag2_bagfile_information": {
        "version": 8, "storage_identifier": "mcap", "relative_file_paths": ["bag_0.mcap"],
        "duration": {"nanoseconds": 0}, "starting_time": {"nanoseconds_since_epoch": 0},
        "message_count": sum(counts.values()), "compression_format": "", "compression_mode": "",
        "topics_with_message_count": [
            {"message_count": counts.get(t, 0), "topic_metadata": {
                "name": t, "type": ty, "serialization_format": "cdr",
                "offered_qos_profiles": QOS_V4}} for t, ty in topics_meta]}}
    (path / "metadata.yaml").write_text(yaml.safe_dump(meta))
    return path


def _reading_bytes(store, n: int) -> list[bytes]:
    return [store.serialize_cdr(readings(store, k, k * 1_000_000), READINGS_TYPE)
            for k in range(n)]


@pytest.mark.parametrize("compression,index", [("zstd", "ALL"), ("lz4", "ALL"), ("none", "ALL"),
                                               ("zstd", "CHUNK"), ("zstd", "NONE")])
def test_channel_without_schema_is_read_with_the_installed_definition(tmp_path, store,
                                                                      compression, index) -> None:
    # 300 readings of ~170 bytes in 2 KiB chunks: many chunks; with every index, with chunk
    # indexes but no message indexes, and with no index at all (read by a scan).
    path = write_mcap(tmp_path / "noschema", [(READINGS, "", "", b"", _reading_bytes(store, 300))],
                      topics_meta=[(READINGS, READINGS_TYPE)], compression=compression,
                      index=index)
    assert storage_counts(path) == {READINGS: 300}
    info = bag_info(path)
    assert [(t.count, t.first_ns, t.last_ns) for t in info.topics] == [
        (300, 1_000_000, 300_000_000)]
    assert info.chunk_compression == ("" if index == "NONE" else compression)
    with open_bag(path) as bag:
        seqs = [bag.deserialize(raw, c.msgtype).sequence for c, _, raw in bag.messages()]
        assert [(t.name, t.msgtype, t.count) for t in bag.topics()] == [
            (READINGS, READINGS_TYPE, 300)]
    assert seqs == list(range(300))


def test_channel_without_schema_of_an_unknown_type_is_named(tmp_path, store) -> None:
    path = write_mcap(tmp_path / "unknown", [("/foo", "", "", b"", [b"\x00\x01\x00\x00"])],
                      topics_meta=[("/foo", "foo_msgs/msg/Bar")])
    with pytest.raises(BagTypeError, match=r"unknown: topic /foo has unknown message type "
                                           r"'foo_msgs/msg/Bar': the bag embeds no definition"):
        open_bag(path)
    with open_bag(path, decode=False) as bag:  # still readable raw (info, play)
        assert [t for _, t, _ in bag.messages()] == [1_000_000]
    path = write_mcap(tmp_path / "untyped", [("/foo", "", "", b"", [b"\x00\x01\x00\x00"])],
                      topics_meta=[])
    with pytest.raises(BagTypeError, match=r"untyped: topic /foo has neither a schema in "
                                           r"bag_0.mcap nor a type in metadata.yaml"):
        open_bag(path)


def test_embedded_ros2msg_definition_of_a_foreign_type_decodes(tmp_path) -> None:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    other = get_typestore(Stores.ROS2_KILTED)
    other.register(get_types_from_msg("float64 value\nstring name", "foo_msgs/msg/Bar"))
    with Writer(tmp_path / "foo", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/foo", "foo_msgs/msg/Bar", typestore=other)
        for k in range(3):
            msg = other.types["foo_msgs/msg/Bar"](value=k * 0.5, name=f"n{k}")
            w.write(conn, k + 1, other.serialize_cdr(msg, "foo_msgs/msg/Bar"))
    with open_bag(tmp_path / "foo") as bag:
        got = [(m.value, m.name) for m in (bag.deserialize(raw, c.msgtype)
                                           for c, _, raw in bag.messages())]
    assert got == [(0.0, "n0"), (0.5, "n1"), (1.0, "n2")]


SRV_TEXT = "---\nbool success\nstring message\n"  # how Iron's ros2 bag embeds an Event type
EVENT = "/set_mode/_service_event"


def test_service_events_are_listed_and_undecodable_definitions_named_in_one_line(
        tmp_path, store, capsys) -> None:
    path = write_mcap(
        tmp_path / "svc",
        [("/chatter", STRING, "ros2msg", b"string data",
          [store.serialize_cdr(store.types[STRING](data="hi"), STRING)] * 2),
         (EVENT, "std_srvs/srv/Trigger_Event", "ros2msg", SRV_TEXT.encode(),
          [b"\x00\x01\x00\x00"] * 4)],
        topics_meta=[("/chatter", STRING), (EVENT, "std_srvs/srv/Trigger_Event")])
    assert main(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"{EVENT}  std_srvs/srv/Trigger_Event  count=4" in out
    assert "(service events: not played unless --include-service-events)" in out
    assert read_counts(path)[0] == {"/chatter": 2, EVENT: 4}
    # A definition that is .srv text (not a message's) cannot decode the event: one line.
    from rig_bridge.typestore import types_from_definition

    with open_bag(path, decode=False) as bag:
        conn = next(c for c in bag.connections if c.topic == EVENT)
        with pytest.raises(BagTypeError, match="service definition") as err:
            types_from_definition(conn.msgtype, conn.msgdef)
        assert "\n" not in str(err.value)


def test_read_counts_are_checked_against_the_storage(tmp_path, store) -> None:
    path = write_talker(tmp_path / "talker", store, StoragePlugin.MCAP)
    with open_bag(path, decode=False) as bag:
        i = next(k for k, c in enumerate(bag.connections) if c.topic == "/topic")
        bag.connections[i] = bag.connections[i]._replace(msgcount=11)  # storage says 11
        with pytest.raises(BagError, match=r"talker: /topic: read 10 messages, the storage "
                                           r"reports 11"):
            list(bag.messages())


def test_metadata_counts_that_disagree_with_the_storage_are_shown(tmp_path, store,
                                                                  capsys) -> None:
    path = write_talker(tmp_path / "talker", store, StoragePlugin.SQLITE3)

    def wrong(info: dict) -> None:
        for t in info["topics_with_message_count"]:
            if t["topic_metadata"]["name"] == "/topic":
                t["message_count"] = 20
    _edit_metadata(path, wrong)
    assert main(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert re.search(r"/topic +std_msgs/msg/String  count=10 ", out)  # the storage's count
    assert "Warning:      metadata.yaml says 20 messages on /topic, the storage holds 10" in out


@pytest.mark.parametrize("text,match", [
    ("hi", r"not rosbag2 metadata \(expected a mapping 'rosbag2_bagfile_information', "
           r"found str\)"),
    ("rosbag2_bagfile_information: [1]", r"not rosbag2 metadata"),
    ("a: [", r"not valid YAML"),
    ("rosbag2_bagfile_information: {version: 10}", r"metadata version 10 is not supported"),
    ("rosbag2_bagfile_information: {storage_identifier: mcap}", r"'version' must be present"),
])
def test_malformed_metadata_is_one_line(tmp_path, text, match, capsys) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "metadata.yaml").write_text(text)
    with pytest.raises(BagError, match=match):
        open_bag(tmp_path / "bag")
    assert main(["bag", "info", str(tmp_path / "bag")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{tmp_path / 'bag' / 'metadata.yaml'}: " in err


def test_missing_storage_file_is_named(tmp_path, store) -> None:
    path = write_split(tmp_path / "wbag", store)
    (path / "wbag_1.mcap").unlink()
    with pytest.raises(BagError, match=r"wbag_1.mcap: storage file listed in metadata.yaml is "
                                       r"missing"):
        open_bag(path)


def test_recover_refuses_a_file_that_is_not_mcap(tmp_path) -> None:
    (tmp_path / "notabag.txt").write_text("hello\n")
    with pytest.raises(BagError, match=r"notabag.txt: not an MCAP file \(it does not start "
                                       r"with the MCAP magic\)"):
        recover(tmp_path / "notabag.txt")


def test_non_cdr_serialization_is_refused(tmp_path, store) -> None:
    path = write_talker(tmp_path / "talker", store, StoragePlugin.SQLITE3)

    def fmt(info: dict) -> None:
        info["topics_with_message_count"][0]["topic_metadata"]["serialization_format"] = "json"
    _edit_metadata(path, fmt)
    with pytest.raises(BagError, match=r"is serialized as 'json'; only cdr can be read"):
        open_bag(path)


def test_info_reads_no_message(tmp_path, store) -> None:
    """info answers from the summary and indexes: a damaged chunk does not change it, while a
    read of the messages names the chunk."""
    path = write_mcap(tmp_path / "bag", [(READINGS, "", "", b"", _reading_bytes(store, 300))],
                      topics_meta=[(READINGS, READINGS_TYPE)])
    before = bag_info(path)
    mcap = path / "bag_0.mcap"
    with mcap.open("rb") as f:
        chunk = sorted(make_reader(f).get_summary().chunk_indexes,
                       key=lambda c: c.chunk_start_offset)[5]
    data = bytearray(mcap.read_bytes())
    start = chunk.chunk_start_offset + chunk.chunk_length - 100
    data[start:start + 50] = b"\xff" * 50
    mcap.write_bytes(bytes(data))
    assert bag_info(path) == before
    with open_bag(path, decode=False) as bag, pytest.raises(
            BagError, match=rf"bag_0.mcap: chunk at byte {chunk.chunk_start_offset} cannot be "
                            r"read .* corrupt file"):
        list(bag.messages())
