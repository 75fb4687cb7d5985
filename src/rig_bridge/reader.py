"""Open a rosbag2 bag (MCAP or sqlite3 storage, written by the recorder, ``ros2 bag`` of any
distribution from Humble to Kilted, or any other ROS 2 tool) with errors that name the file and
say what is wrong.

What it reads: metadata.yaml of versions 1-9; one or several storage files (split bags);
file compression (``*.mcap.zstd``, ``*.db3.zstd``) and message compression (zstd); MCAP chunks
compressed with zstd or lz4; channels without schema. Topics of metadata.yaml are paired with
the storage's channels by topic name and type; QoS is informative. The message counts are
the storage's own (MCAP statistics, sqlite3 rows); a full read checks that it got exactly
that many and raises a BagError naming the topic and both counts otherwise.

Messages are raw CDR bytes, read straight from the storage (no decoding); types are parsed
only when :meth:`BagReader.deserialize` needs them. Timestamps are integer nanoseconds (the
bag's receive time).
"""
from __future__ import annotations

import heapq
import sqlite3
import struct
import sys
import tempfile
from array import array
from itertools import chain
from operator import itemgetter
from pathlib import Path, PurePath
from types import TracebackType
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Mapping, NamedTuple

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
    Qos,
)

from .errors import BagError, BagTypeError
from .writer import PARTIAL_SUFFIX

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["TopicSummary", "BagReader", "open_bag", "storage_files", "is_service_event"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
METADATA_VERSIONS = range(1, 10)  # rosbag2 metadata versions this reader knows
SERVICE_EVENT_SUFFIX = "/_service_event"  # topics of rosbag2's service recording (Iron+)

_OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x05, 0x06, 0x07
_OP_SCHEMA, _OP_CHANNEL = 0x03, 0x04
_REC_LEN = struct.Struct("<Q")  # record length after the opcode byte
_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish time
_MSG_DATA = _MSG_HEAD.size  # offset of a message's data within its record
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, size, crc
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_BY_TIME = itemgetter(1)


class TopicSummary(NamedTuple):
    """One topic of a bag: name, type, message count and the QoS it was offered with."""

    name: str
    msgtype: str
    count: int  # type: ignore[assignment]  # shadows tuple.count; the name is API
    qos: list[Qos]


def is_service_event(topic: str) -> bool:
    """True for a service-event topic (``/<service>/_service_event``)."""
    return topic.endswith(SERVICE_EVENT_SUFFIX)


def storage_files(path: Path) -> list[Path]:
    """Storage files of a bag folder (``*.mcap``, ``*.db3``, also zstd-compressed), sorted."""
    return sorted(p for pattern in ("*.mcap", "*.db3", "*.mcap.zstd", "*.db3.zstd")
                  for p in path.glob(pattern))


def _recover_hint(path: Path) -> str:
    return f" `magbrake bag recover {path}` rebuilds a bag from its complete chunks."


def _check_folder(path: Path) -> None:
    if not path.exists():
        raise BagError(f"{path}: no such bag.")
    if path.is_file():
        if path.suffix == ".mcap":
            raise BagError(
                f"{path}: a bare MCAP file, not a rosbag2 folder (no metadata.yaml)."
                + _recover_hint(path)
            )
        raise BagError(f"{path}: not a rosbag2 folder (a bag is a folder with metadata.yaml).")
    if not (path / "metadata.yaml").is_file():
        inner = [p for p in path.iterdir() if p.is_dir()]
        unfinished = path.name.endswith(PARTIAL_SUFFIX) or any(storage_files(p) for p in inner)
        what = "an unfinished recording (the recorder was killed?)" if unfinished else "not a bag"
        mcaps = [f for f in storage_files(path) if f.suffix == ".mcap"]
        hint = _recover_hint(path) if unfinished or len(mcaps) == 1 else ""
        raise BagError(f"{path}: metadata.yaml is missing: {what}.{hint}")


# -- metadata.yaml ----------------------------------------------------------------------------
class _MetaTopic(NamedTuple):
    name: str
    msgtype: str
    count: int  # type: ignore[assignment]  # shadows tuple.count; the name is API
    serialization_format: str
    qos: list[Qos]
    digest: str


class _Metadata(NamedTuple):
    version: int
    storage_identifier: str
    files: list[str]
    compression_mode: str  # "", "file" or "message"
    compression_format: str
    message_count: int
    topics: list[_MetaTopic]
    custom_data: dict[str, str]
    ros_distro: str


def normalize_type(name: str) -> str:
    """``pkg/Type`` (some writers drop the interface kind) -> ``pkg/msg/Type``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _parse_qos(text: Any, where: str) -> list[Qos]:
    if not text:
        return []
    from rosbags.rosbag2.metadata import parse_qos

    try:
        items = _yaml_load(text) if isinstance(text, str) else text
        return parse_qos(items) if isinstance(items, list) else []
    except Exception:  # QoS is informative; an unreadable profile is none
        return []


def _yaml_load(text: str) -> Any:
    import yaml

    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def _load_metadata(path: Path) -> _Metadata:
    yaml_path = path / "metadata.yaml"
    try:
        doc = _yaml_load(yaml_path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise BagError(f"{yaml_path}: not rosbag2 metadata (not UTF-8 text).") from None
    except OSError as exc:
        raise BagError(f"{yaml_path}: cannot read: {exc.strerror or exc}.") from None
    except Exception as exc:  # yaml.YAMLError
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise BagError(f"{yaml_path}: not valid YAML: {first}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        found = type(doc).__name__ if not isinstance(doc, dict) else f"keys {sorted(doc)[:5]}"
        raise BagError(f"{yaml_path}: not rosbag2 metadata (expected a mapping "
                       f"'rosbag2_bagfile_information', found {found}).")

    def field(key: str, kind: type, default: Any = None) -> Any:
        value = info.get(key, default)
        if value is None:
            value = default
        if value is None or not isinstance(value, kind):
            want = "present" if value is None else f"a {kind.__name__}, found {value!r:.40}"
            raise BagError(f"{yaml_path}: malformed bag metadata: '{key}' must be {want}.")
        return value

    version = field("version", int)
    if version not in METADATA_VERSIONS:
        raise BagError(f"{yaml_path}: rosbag2 metadata version {version} is not supported "
                       f"(this reader knows {METADATA_VERSIONS[0]}-{METADATA_VERSIONS[-1]}).")
    topics = []
    for k, item in enumerate(field("topics_with_message_count", list, [])):
        meta = item.get("topic_metadata") if isinstance(item, dict) else None
        if not isinstance(meta, dict) or not isinstance(meta.get("name"), str) \
                or not isinstance(meta.get("type"), str):
            raise BagError(f"{yaml_path}: malformed bag metadata: topic entry {k + 1} has no "
                           "topic_metadata with a name and a type.")
        count = item.get("message_count", 0)
        topics.append(_MetaTopic(
            meta["name"], normalize_type(meta["type"]), int(count) if isinstance(count, int) else 0,
            str(meta.get("serialization_format") or "cdr"),
            _parse_qos(meta.get("offered_qos_profiles"), str(yaml_path)),
            str(meta.get("type_description_hash") or "")))
    files = [PurePath(str(p)).name for p in field("relative_file_paths", list, [])]
    mode = str(info.get("compression_mode") or "").lower()
    custom = info.get("custom_data")
    return _Metadata(
        version, str(info.get("storage_identifier") or ""), files,
        "" if mode == "none" else mode, str(info.get("compression_format") or "").lower(),
        int(info.get("message_count") or 0), topics,
        {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {},
        str(info.get("ros_distro") or ""))


# -- storage ----------------------------------------------------------------------------------
class _Channel(NamedTuple):
    """A channel (MCAP) or topic row (sqlite3) of one storage file."""

    key: int  # channel id / topic id within the file
    topic: str
    msgtype: str
    encoding: str  # message encoding / serialization format
    msgdef: MessageDefinition
    digest: str
    qos: list[Qos]
    count: int  # type: ignore[assignment]  # messages in this file (shadows tuple.count)
    first_ns: int  # receive time of the first message [ns]; -1 if unknown
    last_ns: int


def _zstd_decompress() -> Any:
    if sys.version_info >= (3, 14):
        from compression import zstd
    else:
        from backports import zstd
    return zstd.decompress


def _decompressor(name: str, where: Path) -> Any:
    if name == "":
        return None
    if name == "zstd":
        return _zstd_decompress()
    if name == "lz4":
        import lz4.frame

        return lz4.frame.decompress
    raise BagError(f"{where}: chunks compressed with {name!r}, which this reader cannot "
                   "decompress (zstd, lz4 or none).")


def _msgdef(encoding: str, data: bytes) -> MessageDefinition:
    fmt = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}.get(
        encoding, MessageDefinitionFormat.NONE)
    text = data.decode("utf-8", "replace") if fmt != MessageDefinitionFormat.NONE else ""
    return MessageDefinition(fmt, text)


class _McapFile:
    """One MCAP storage file: channels from its summary section, messages read chunk by chunk
    with the chunk index (or by a scan of the file when it has no summary)."""

    storage = "mcap"

    def __init__(self, path: Path, shown: Path) -> None:
        from mcap.exceptions import McapError
        from mcap.reader import SeekingReader

        self.path, self.shown = path, shown
        self.f = path.open("rb")
        try:
            if self.f.read(8) != MCAP_MAGIC:
                raise BagError(f"{shown}: cannot open the bag: File magic is invalid "
                               "(not an MCAP file).")
            self.f.seek(-8, 2)
            if self.f.tell() < 8 or self.f.read(8) != MCAP_MAGIC:
                raise BagError(f"{shown}: cannot open the bag: no MCAP footer - truncated or "
                               "corrupt (not finalised?)")
            self.f.seek(0)
            try:
                summary = SeekingReader(self.f).get_summary()
            except (McapError, EOFError, ValueError, struct.error, UnicodeDecodeError) as exc:
                raise BagError(f"{shown}: cannot open the bag: unreadable summary section "
                               f"({exc}) - truncated or corrupt") from None
            self.summary = summary
            if (summary is None or summary.statistics is None or not summary.chunk_indexes
                    and summary.statistics.message_count):
                self._scan()  # no summary, statistics or index: read the file once
            else:
                self._from_summary()
        except BaseException:
            self.f.close()
            raise

    def _from_summary(self) -> None:
        s = self.summary
        assert s is not None and s.statistics is not None  # __init__ scans the file otherwise
        counts = s.statistics.channel_message_counts
        self.chunks = sorted(s.chunk_indexes, key=lambda c: (c.message_start_time,
                                                             c.chunk_start_offset))
        self.chunk_compression: set[str] = {c.compression or "none" for c in self.chunks}
        self.start_ns = s.statistics.message_start_time
        self.end_ns = s.statistics.message_end_time
        self.channels = {}
        for ch in s.channels.values():
            schema = s.schemas.get(ch.schema_id)
            self.channels[ch.id] = _Channel(
                ch.id, ch.topic, normalize_type(schema.name) if schema else "",
                ch.message_encoding,
                _msgdef(schema.encoding, schema.data) if schema else _msgdef("", b""),
                ch.metadata.get("topic_type_hash", ""),
                _parse_qos(ch.metadata.get("offered_qos_profiles", ""), str(self.shown)),
                counts.get(ch.id, 0), -1, -1)
        self.scanned: list | None = None

    def _scan(self) -> None:
        """Channels, counts and messages from one pass over every record."""
        from mcap.exceptions import McapError
        from mcap.records import Channel, Chunk, Message, Schema
        from mcap.stream_reader import StreamReader, get_chunk_data_stream

        schemas: dict[int, Any] = {}
        chans: dict[int, Any] = {}
        msgs: list[tuple[int, int, bytes]] = []
        self.f.seek(0)
        try:
            for record in StreamReader(self.f, skip_magic=False).records:
                inner: Iterable[Any] = (record,)
                if isinstance(record, Chunk):
                    stream = get_chunk_data_stream(record)[0]
                    # mcap annotates StreamReader's input as a file; it reads a ReadDataStream.
                    inner = StreamReader(stream, skip_magic=True).records  # type: ignore[arg-type]
                for rec in inner:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        chans[rec.id] = rec
                    elif isinstance(rec, Message):
                        msgs.append((rec.channel_id, rec.log_time, rec.data))
        except (McapError, EOFError, ValueError, struct.error) as exc:
            raise BagError(f"{self.shown}: cannot open the bag: {exc} - truncated or "
                           "corrupt") from None
        msgs.sort(key=_BY_TIME)
        self.scanned = msgs
        self.chunks = []
        self.chunk_compression = set()
        self.start_ns = msgs[0][1] if msgs else 0
        self.end_ns = msgs[-1][1] if msgs else 0
        counts: dict[int, int] = {}
        first: dict[int, int] = {}
        last: dict[int, int] = {}
        for cid, t, _ in msgs:
            counts[cid] = counts.get(cid, 0) + 1
            first.setdefault(cid, t)
            last[cid] = t
        self.channels = {}
        for ch in chans.values():
            schema = schemas.get(ch.schema_id)
            self.channels[ch.id] = _Channel(
                ch.id, ch.topic, normalize_type(schema.name) if schema else "",
                ch.message_encoding,
                _msgdef(schema.encoding, schema.data) if schema else _msgdef("", b""),
                ch.metadata.get("topic_type_hash", ""),
                _parse_qos(ch.metadata.get("offered_qos_profiles", ""), str(self.shown)),
                counts.get(ch.id, 0), first.get(ch.id, -1), last.get(ch.id, -1))

    def topic_times(self) -> dict[int, tuple[int, int]]:
        """Channel id -> (first, last) receive time [ns] from the message indexes of the first
        and last chunk holding the channel (two small reads per channel, no message read)."""
        if self.scanned is not None:
            return {c.key: (c.first_ns, c.last_ns) for c in self.channels.values()}
        out: dict[int, tuple[int, int]] = {}
        for cid in self.channels:
            holding = [c for c in self.chunks if cid in c.message_index_offsets]
            if not holding:
                continue
            times = [t for c in {id(holding[0]): holding[0], id(holding[-1]): holding[-1]}.values()
                     for t in self._index_times(c.message_index_offsets[cid])]
            if times:
                out[cid] = (min(times), max(times))
        return out

    def _index_times(self, offset: int) -> list[int]:
        self.f.seek(offset)
        head = self.f.read(9 + 2 + 4)
        if len(head) < 15 or head[0] != _OP_MESSAGE_INDEX:
            return []
        size = _U32.unpack_from(head, 11)[0]
        entries = array("Q")
        entries.frombytes(self.f.read(size - size % 16))
        if sys.byteorder != "little":
            entries.byteswap()
        pairs = entries[0::2]
        return [min(pairs), max(pairs)] if pairs else []

    def messages(self, conns: Mapping[int, Connection], start: int | None,
                 stop: int | None) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, receive time [ns], data) of the channels in ``conns``, time order."""
        lo = -1 if start is None else start
        hi = 2**64 if stop is None else stop
        if self.scanned is not None:
            for cid, t, data in self.scanned:
                conn = conns.get(cid)
                if conn is not None and lo <= t < hi:
                    yield conn, t, data
            return
        chunks = [c for c in self.chunks if c.message_end_time >= lo and c.message_start_time < hi
                  and (not c.message_index_offsets  # no message index: read to know
                       or any(k in conns for k in c.message_index_offsets))]
        # Chunks whose time ranges overlap are read together and merged; usually each run
        # is one chunk (the writer closes a chunk before it opens the next).
        run: list = []
        run_end = -1
        for chunk in chain(chunks, [None]):
            if chunk is not None and (not run or chunk.message_start_time <= run_end):
                run.append(chunk)
                run_end = max(run_end, chunk.message_end_time)
                continue
            batch: list[tuple[Connection, int, bytes]] = []
            for c in run:
                self._read_chunk(c, conns, batch)
            batch.sort(key=_BY_TIME)  # linear when already in order
            if start is not None or stop is not None:
                batch = [m for m in batch if lo <= m[1] < hi]
            yield from batch
            run, run_end = ([chunk], chunk.message_end_time) if chunk is not None else ([], -1)

    def _read_chunk(self, index: Any, conns: Mapping[int, Connection],
                    out: list[tuple[Connection, int, bytes]]) -> None:
        self.f.seek(index.chunk_start_offset)
        raw = self.f.read(index.chunk_length)
        try:
            op, _, _, _, size, _ = _CHUNK_HEAD.unpack_from(raw, 0)
            pos = _CHUNK_HEAD.size
            name_len = _U32.unpack_from(raw, pos)[0]
            compression = raw[pos + 4: pos + 4 + name_len].decode()
            pos += 4 + name_len
            records_len = _U64.unpack_from(raw, pos)[0]
            records = raw[pos + 8: pos + 8 + records_len]
            if op != _OP_CHUNK or len(records) != records_len:
                raise ValueError("not a complete chunk record")
            decompress = _decompressor(compression, self.shown)
            buf = decompress(records) if decompress is not None else records
        except BagError:
            raise
        except Exception as exc:  # struct.error, zstd/lz4 errors: a damaged chunk
            raise BagError(f"{self.shown}: chunk at byte {index.chunk_start_offset} cannot be "
                           f"read ({exc}) - corrupt file") from None
        _parse_records(buf, conns, out, self.shown)

    def close(self) -> None:
        self.f.close()


def _parse_records(buf: bytes, conns: Mapping[int, Connection],
                   out: list[tuple[Connection, int, bytes]], shown: Path) -> None:
    """Append the messages of a chunk's records on the channels in ``conns`` to ``out``."""
    head, rec_len, get = _MSG_HEAD.unpack_from, _REC_LEN.unpack_from, conns.get
    append = out.append
    off, end = 0, len(buf)
    try:
        while off < end:
            if buf[off] == _OP_MESSAGE:
                _, length, cid, _, t, _ = head(buf, off)
                conn = get(cid)
                if conn is not None:
                    append((conn, t, buf[off + _MSG_DATA: off + 9 + length]))
            else:
                length = rec_len(buf, off + 1)[0]
            off += 9 + length
    except struct.error:
        raise BagError(f"{shown}: a chunk ends inside a record - corrupt file") from None


class _Sqlite3File:
    """One rosbag2 sqlite3 database (tables topics, messages; message_definitions from Iron)."""

    storage = "sqlite3"

    def __init__(self, path: Path, shown: Path) -> None:
        self.path, self.shown = path, shown
        try:
            self.db = sqlite3.connect(f"file:{path}?mode=ro", uri=True, check_same_thread=False)
            tables = {r[0] for r in self.db.execute(
                "SELECT name FROM sqlite_master WHERE type='table'")}
        except sqlite3.Error as exc:
            raise BagError(f"{shown}: cannot open the bag: {exc}.") from None
        if not {"topics", "messages"} <= tables:
            self.db.close()
            raise BagError(f"{shown}: not a rosbag2 sqlite3 database (no topics/messages table).")
        try:
            cols = {r[1] for r in self.db.execute("PRAGMA table_info(topics)")}
            qos_col = "offered_qos_profiles" if "offered_qos_profiles" in cols else "''"
            hash_col = "type_description_hash" if "type_description_hash" in cols else "''"
            rows = self.db.execute(
                f"SELECT id, name, type, serialization_format, {qos_col}, {hash_col} "
                "FROM topics").fetchall()
            stats = {r[0]: r[1:] for r in self.db.execute(
                "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages "
                "GROUP BY topic_id")}
            defs: dict[str, tuple[str, bytes]] = {}
            if "message_definitions" in tables:
                for name, enc, text in self.db.execute(
                        "SELECT topic_type, encoding, encoded_message_definition "
                        "FROM message_definitions"):
                    if text:
                        defs[normalize_type(name)] = (enc, text.encode() if isinstance(
                            text, str) else text)
        except sqlite3.Error as exc:
            self.db.close()
            raise BagError(f"{shown}: cannot open the bag: {exc}.") from None
        self.channels: dict[int, _Channel] = {}
        for key, name, msgtype, fmt, qos, digest in rows:
            msgtype = normalize_type(msgtype)
            count, first, last = stats.get(key, (0, -1, -1))
            self.channels[key] = _Channel(
                key, name, msgtype, fmt or "cdr", _msgdef(*defs.get(msgtype, ("", b""))),
                digest or "", _parse_qos(qos, str(shown)), count, first, last)
        known = [c for c in self.channels.values() if c.count]
        self.start_ns = min((c.first_ns for c in known), default=0)
        self.end_ns = max((c.last_ns for c in known), default=0)

    def topic_times(self) -> dict[int, tuple[int, int]]:
        return {c.key: (c.first_ns, c.last_ns) for c in self.channels.values() if c.count}

    def messages(self, conns: Mapping[int, Connection], start: int | None,
                 stop: int | None) -> Iterator[tuple[Connection, int, bytes]]:
        if not conns:
            return
        ids = ",".join(str(int(k)) for k in conns)
        query = f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({ids})"
        params: list[int] = []
        if start is not None:
            query, params = query + " AND timestamp >= ?", [*params, start]
        if stop is not None:
            query, params = query + " AND timestamp < ?", [*params, stop]
        try:
            cursor = self.db.execute(query + " ORDER BY timestamp, id", params)
            while rows := cursor.fetchmany(4096):
                for key, t, data in rows:
                    yield conns[key], t, data
        except sqlite3.Error as exc:
            raise BagError(f"{self.shown}: cannot read messages: {exc}.") from None

    def close(self) -> None:
        self.db.close()


def _open_storage(path: Path, shown: Path) -> _McapFile | _Sqlite3File:
    with path.open("rb") as f:
        magic = f.read(16)
    if magic.startswith(MCAP_MAGIC):
        return _McapFile(path, shown)
    if magic == SQLITE_MAGIC:
        return _Sqlite3File(path, shown)
    if path.suffix == ".mcap":
        return _McapFile(path, shown)  # names what is wrong with it
    raise BagError(f"{shown}: cannot open the bag: neither MCAP nor sqlite3 (unknown file "
                   "magic).")


# -- the bag ----------------------------------------------------------------------------------
class BagReader:
    """A bag opened for reading. Use as a context manager or call :meth:`close`."""

    def __init__(self, path: Path, meta: _Metadata, files: list, tmpdir: Any,
                 typestore: Typestore | None) -> None:
        self.path = path
        self.metadata_version = meta.version
        self.compression = (f"{meta.compression_format or 'zstd'} ({meta.compression_mode})"
                            if meta.compression_mode else "")
        self.ros_distro = meta.ros_distro
        self._custom = meta.custom_data
        self._files = files
        self._tmpdir = tmpdir
        self._message_zstd = meta.compression_mode == "message"
        self._base_store = typestore
        self._store: Typestore | None = None
        self._type_errors: dict[str, str] = {}
        self.warnings: list[str] = []
        self.connections: list[Connection] = []
        # (file index, channel key) -> connection; one connection per (topic, type)
        self._routes: list[dict[int, Connection]] = [{} for _ in files]
        self._pair(meta)
        active = [f for f in files if any(c.count for c in f.channels.values())]
        self.start_ns = min((f.start_ns for f in active), default=0)  # first message [ns]
        self.end_ns = max((f.end_ns for f in active), default=0)  # last message [ns]

    def _pair(self, meta: _Metadata) -> None:
        by_key: dict[tuple[str, str], list[tuple[int, _Channel]]] = {}
        for k, f in enumerate(self._files):
            for ch in f.channels.values():
                by_key.setdefault((ch.topic, ch.msgtype), []).append((k, ch))
        # A channel without schema has no type of its own: it takes the metadata's.
        meta_types = {t.name: t.msgtype for t in meta.topics}
        for key in [k for k in by_key if not k[1]]:
            chans = by_key.pop(key)
            msgtype = meta_types.get(key[0], "")
            if not msgtype:
                raise BagTypeError(f"{self.path}: topic {key[0]} has neither a schema in "
                                   f"{self._files[chans[0][0]].shown.name} nor a type in "
                                   "metadata.yaml.")
            by_key.setdefault((key[0], msgtype), []).extend(chans)
        meta_by_key = {(t.name, t.msgtype): t for t in meta.topics}
        for t in meta.topics:  # listed, but no storage file has a channel of it
            if (t.name, t.msgtype) not in by_key:
                by_key[(t.name, t.msgtype)] = []
        for cid, (topic, msgtype) in enumerate(sorted(by_key), start=1):
            chans = by_key[(topic, msgtype)]
            mt = meta_by_key.get((topic, msgtype))
            if not chans:
                assert mt is not None
                if mt.count:
                    self.warnings.append(f"metadata.yaml says {mt.count} messages on {topic}, "
                                         "no storage file has that topic")
                self.connections.append(Connection(
                    cid, topic, msgtype, MessageDefinition(MessageDefinitionFormat.NONE, ""),
                    mt.digest, 0, ConnectionExtRosbag2("cdr", mt.qos), self))
                continue
            encodings = {ch.encoding for _, ch in chans}
            if mt is not None:
                encodings.add(mt.serialization_format)
            if bad := sorted(e for e in encodings if e != "cdr"):
                raise BagError(f"{self.path}: topic {topic} is serialized as {bad[0]!r}; only "
                               "cdr can be read.")
            count = sum(ch.count for _, ch in chans)
            if mt is not None and mt.count != count:
                self.warnings.append(f"metadata.yaml says {mt.count} messages on {topic}, the "
                                     f"storage holds {count}")
            msgdef = next((ch.msgdef for _, ch in chans
                           if ch.msgdef.format != MessageDefinitionFormat.NONE), chans[0][1].msgdef)
            digest = next((ch.digest for _, ch in chans if ch.digest), mt.digest if mt else "")
            qos = next((ch.qos for _, ch in chans if ch.qos), mt.qos if mt else [])
            conn = Connection(cid, topic, msgtype, msgdef, digest, count,
                              ConnectionExtRosbag2("cdr", qos), self)
            self.connections.append(conn)
            for k, ch in chans:
                self._routes[k][ch.key] = conn

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns)

    @property
    def message_count(self) -> int:
        return int(sum(c.msgcount for c in self.connections))

    @property
    def storage(self) -> str:
        """The storage format of the files ("mcap" or "sqlite3"), from their content."""
        kinds = sorted({f.storage for f in self._files})
        return "+".join(kinds) if kinds else "none"

    @property
    def chunk_compression(self) -> str:
        """Compression of the MCAP chunks ("zstd", "lz4", "none"; "" without chunk index)."""
        kinds = set().union(*(getattr(f, "chunk_compression", set()) for f in self._files))
        return "+".join(sorted(kinds))

    @property
    def files(self) -> list[Path]:
        return [f.shown for f in self._files]

    @property
    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of metadata.yaml (labels such as ``synthetic``)."""
        return dict(self._custom)

    def topics(self) -> list[TopicSummary]:
        """Topics sorted by name; a topic recorded with several types is summed."""
        by_name: dict[str, TopicSummary] = {}
        for conn in self.connections:
            old = by_name.get(conn.topic)
            count = conn.msgcount + (old.count if old else 0)
            qos = (list(conn.ext.offered_qos_profiles)
                   if isinstance(conn.ext, ConnectionExtRosbag2) else [])
            by_name[conn.topic] = TopicSummary(conn.topic, conn.msgtype, count, qos)
        return [by_name[k] for k in sorted(by_name)]

    def topic_times(self) -> dict[str, tuple[int, int]]:
        """Topic -> (first, last) receive time [ns], from the storage's indexes (no message
        is read for an MCAP file with a summary)."""
        out: dict[str, tuple[int, int]] = {}
        for k, f in enumerate(self._files):
            for key, (t0, t1) in f.topic_times().items():
                conn = self._routes[k].get(key)
                if conn is None or t0 < 0:
                    continue
                old = out.get(conn.topic)
                out[conn.topic] = (min(t0, old[0]), max(t1, old[1])) if old else (t0, t1)
        if missing := [c.topic for c in self.connections if c.msgcount and c.topic not in out]:
            for conn, t, _ in self.messages(topics=missing):  # files without message index
                old = out.get(conn.topic)
                out[conn.topic] = (old[0], t) if old else (t, t)
        return out

    def check_types(self, expected: Mapping[str, str]) -> None:
        """Raise BagTypeError if a topic of ``expected`` (topic -> type) carries another type."""
        for topic in self.topics():
            want = expected.get(topic.name)
            if want is not None and topic.msgtype != want:
                raise BagTypeError(
                    f"{self.path}: topic {topic.name} carries {topic.msgtype}, expected {want}."
                )

    def messages(
        self,
        *,
        topics: Iterable[str] | None = None,
        start_ns: int | None = None,
        stop_ns: int | None = None,
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, receive time [ns], CDR bytes) in time order, optionally filtered.

        A read of the whole bag (no start/stop) checks that it got as many messages of each
        topic as the storage reports, and raises BagError naming the topic otherwise."""
        wanted = set(topics) if topics is not None else None
        selected = {c.id for c in self.connections if wanted is None or c.topic in wanted}
        if not selected:
            return
        streams = []
        for k, f in enumerate(self._files):
            conns = {key: c for key, c in self._routes[k].items() if c.id in selected}
            if conns:
                streams.append((f, f.messages(conns, start_ns, stop_ns)))
        streams.sort(key=lambda s: s[0].start_ns)
        sequential = all(a[0].end_ns <= b[0].start_ns
                         for a, b in zip(streams, streams[1:], strict=False))
        merged: Iterator[Any] = (chain.from_iterable(s for _, s in streams) if sequential
                                 else heapq.merge(*(s for _, s in streams), key=_BY_TIME))
        if self._message_zstd:
            merged = self._decompressed(merged)
        read = 0
        for item in merged:
            read += 1
            yield item
        if start_ns is None and stop_ns is None:
            expected = sum(c.msgcount for c in self.connections if c.id in selected)
            if read != expected:
                self._raise_count_mismatch(selected)

    def _decompressed(self, items: Iterable[tuple[Connection, int, bytes]]) -> Iterator:
        decompress = _zstd_decompress()
        for conn, t, data in items:
            try:
                yield conn, t, decompress(data)
            except Exception as exc:  # zstd errors
                raise BagError(f"{self.path}: a message of {conn.topic} at {t} ns cannot be "
                               f"decompressed ({exc}).") from None

    def _raise_count_mismatch(self, selected: set[int]) -> None:
        counts: dict[int, int] = {}
        for k, f in enumerate(self._files):
            conns = {key: c for key, c in self._routes[k].items() if c.id in selected}
            for conn, _, _ in f.messages(conns, None, None):
                counts[conn.id] = counts.get(conn.id, 0) + 1
        wrong = [f"{c.topic}: read {counts.get(c.id, 0)} messages, the storage reports "
                 f"{c.msgcount}" for c in self.connections
                 if c.id in selected and counts.get(c.id, 0) != c.msgcount]
        raise BagError(f"{self.path}: " + "; ".join(wrong or ["message count mismatch"]) + ".")

    # -- decoding -----------------------------------------------------------------------------
    @property
    def typestore(self) -> Typestore:
        """Kilted + magbrake types, plus the definitions embedded in the bag for the others
        (parsed on first use)."""
        if self._store is None:
            self._store = self._build_store()
        return self._store

    def _build_store(self) -> Typestore:
        from .typestore import fresh_typestore, magbrake_typestore, types_from_definition

        base = self._base_store if self._base_store is not None else magbrake_typestore()
        embedded = {c.msgtype: c for c in self.connections if c.msgtype not in base.fielddefs
                    and c.msgdef.format != MessageDefinitionFormat.NONE}
        if not embedded:
            return base
        store = fresh_typestore() if self._base_store is None else base
        for msgtype, conn in embedded.items():
            try:
                store.register(types_from_definition(msgtype, conn.msgdef))
            except BagTypeError as exc:
                self._type_errors[msgtype] = f"topic {conn.topic}: {exc}"
        return store

    def check_known_types(self) -> None:
        """Raise BagTypeError for a topic whose type can be neither parsed from the bag nor
        found among the Kilted and magbrake types."""
        store = self.typestore
        for conn in self.connections:
            if conn.msgtype in store.fielddefs:
                continue
            if conn.msgtype in self._type_errors:
                raise BagTypeError(f"{self.path}: {self._type_errors[conn.msgtype]}")
            raise BagTypeError(
                f"{self.path}: topic {conn.topic} has unknown message type {conn.msgtype!r}: "
                "the bag embeds no definition of it and it is not a Kilted or magbrake type.")

    def deserialize(self, data: bytes, msgtype: str) -> Any:
        store = self.typestore
        try:
            return store.deserialize_cdr(data, msgtype)
        except KeyError:
            why = self._type_errors.get(msgtype, f"no definition of {msgtype} (the bag embeds "
                                                 "none and it is not a Kilted or magbrake type)")
            raise BagTypeError(f"{self.path}: cannot decode a {msgtype} message: {why}") from None
        except Exception as exc:  # struct/index errors of a short or foreign message
            raise BagTypeError(f"{self.path}: cannot decode a {msgtype} message: "
                               f"{type(exc).__name__}: {exc}") from None

    def close(self) -> None:
        for f in self._files:
            f.close()
        self._files = []
        if self._tmpdir is not None:
            self._tmpdir.cleanup()
            self._tmpdir = None

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _storage_paths(path: Path, meta: _Metadata) -> list[Path]:
    names = meta.files or [p.name for p in storage_files(path)]
    paths = [path / n for n in names]
    if missing := [p for p in paths if not p.is_file()]:
        raise BagError(f"{missing[0]}: storage file listed in metadata.yaml is missing"
                       + (f" ({len(missing)} files missing)." if len(missing) > 1 else "."))
    if not paths and meta.message_count:
        raise BagError(f"{path}: metadata.yaml lists no storage file.")
    return paths


def _decompress_files(paths: list[Path], meta: _Metadata) -> tuple[list[Path], Any]:
    if meta.compression_mode == "file":
        tmp = tempfile.TemporaryDirectory(prefix="magbrake-bag-")
        out = []
        decompress = _zstd_decompress()
        for p in paths:
            target = Path(tmp.name) / (p.name[:-5] if p.name.endswith(".zstd") else p.name)
            try:
                target.write_bytes(decompress(p.read_bytes()))
            except Exception as exc:  # zstd errors
                tmp.cleanup()
                raise BagError(f"{p}: cannot decompress the zstd-compressed file "
                               f"({exc}).") from None
            out.append(target)
        return out, tmp
    return paths, None


def open_bag(
    path: Path | str,
    *,
    typestore: Typestore | None = None,
    allow_empty: bool = False,
    expected_types: Mapping[str, str] | None = None,
    decode: bool = True,
) -> BagReader:
    """Open a rosbag2 folder. ``typestore`` decodes types whose definitions are not embedded
    (default: Kilted + magbrake_msgs). ``expected_types`` (topic -> type) rejects wrong types
    on known topics. ``decode=False`` (raw reading: info, play) skips parsing the types.
    Raises BagError / BagTypeError naming the file."""
    path = Path(path)
    _check_folder(path)
    meta = _load_metadata(path)
    if meta.compression_mode not in ("", "file", "message"):
        raise BagError(f"{path / 'metadata.yaml'}: unknown compression mode "
                       f"{meta.compression_mode!r} (file, message or none).")
    if meta.compression_mode and meta.compression_format not in ("", "zstd"):
        raise BagError(f"{path}: compressed with {meta.compression_format!r}; only zstd can be "
                       "read.")
    paths = _storage_paths(path, meta)
    real, tmpdir = _decompress_files(paths, meta)
    files: list = []
    try:
        for p, shown in zip(real, paths, strict=True):
            files.append(_open_storage(p, shown))
        bag = BagReader(path, meta, files, tmpdir, typestore)
    except BaseException:
        for f in files:
            f.close()
        if tmpdir is not None:
            tmpdir.cleanup()
        raise
    try:
        if decode:
            bag.check_known_types()
        if not allow_empty and bag.message_count == 0:
            raise BagError(f"{path}: the bag holds no messages.")
        if expected_types:
            bag.check_types(expected_types)
    except BaseException:
        bag.close()
        raise
    return bag
