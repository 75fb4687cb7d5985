"""Open a rosbag2 bag (MCAP or sqlite3 storage, written by the recorder, ``ros2 bag`` or any
other ROS 2 tool) with errors that name the file and say what is wrong.

Timestamps are integer nanoseconds (the bag's receive time).
"""
from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Any, Iterable, Iterator, Mapping, NamedTuple

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection, ConnectionExtRosbag2, Qos
from rosbags.rosbag2 import ReaderError
from rosbags.typesys.store import Typestore

from .errors import BagError, BagTypeError
from .typestore import magbrake_typestore
from .writer import PARTIAL_SUFFIX

__all__ = ["TopicSummary", "BagReader", "open_bag", "storage_files"]


class TopicSummary(NamedTuple):
    """One topic of a bag: name, type, message count and the QoS it was offered with."""

    name: str
    msgtype: str
    count: int
    qos: list[Qos]


def storage_files(path: Path) -> list[Path]:
    """Storage files of a bag folder (``*.mcap``, ``*.db3``), sorted."""
    return sorted([*path.glob("*.mcap"), *path.glob("*.db3")])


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
        files = storage_files(path)
        hint = _recover_hint(path) if unfinished or any(f.suffix == ".mcap" for f in files) else ""
        raise BagError(f"{path}: metadata.yaml is missing: {what}.{hint}")


class BagReader:
    """A bag opened for reading. Use as a context manager or call :meth:`close`."""

    def __init__(self, path: Path, reader: AnyReader) -> None:
        self.path = path
        self._reader = reader
        self.connections: list[Connection] = list(reader.connections)
        self.typestore: Typestore = reader.typestore
        self.start_ns = int(reader.start_time)  # receive time of the first message [ns]
        self.end_ns = int(reader.end_time) - 1  # of the last (rosbags reports last + 1 ns)

    @property
    def duration_ns(self) -> int:
        return max(0, self.end_ns - self.start_ns)

    @property
    def message_count(self) -> int:
        return int(sum(c.msgcount for c in self.connections))

    @property
    def storage(self) -> str:
        files = storage_files(self.path)
        return "sqlite3" if files and files[0].suffix == ".db3" else "mcap"

    @property
    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of metadata.yaml (labels such as ``synthetic``)."""
        storage = getattr(self._reader.readers[0], "storage", None)  # rosbags DirectoryReader
        meta = getattr(storage, "metadata", None)
        return dict(getattr(meta, "custom", None) or {})

    def topics(self) -> list[TopicSummary]:
        """Topics sorted by name; a topic recorded over several connections is summed."""
        by_name: dict[str, TopicSummary] = {}
        for conn in self.connections:
            qos = conn.ext.offered_qos_profiles if isinstance(conn.ext, ConnectionExtRosbag2) else []
            old = by_name.get(conn.topic)
            count = conn.msgcount + (old.count if old else 0)
            by_name[conn.topic] = TopicSummary(conn.topic, conn.msgtype, count, list(qos))
        return [by_name[k] for k in sorted(by_name)]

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
        """(connection, receive time [ns], CDR bytes) in time order, optionally filtered."""
        wanted = set(topics) if topics is not None else None
        conns = [c for c in self.connections if wanted is None or c.topic in wanted]
        if not conns:
            return
        try:
            yield from self._reader.messages(connections=conns, start=start_ns, stop=stop_ns)
        except (ReaderError, AnyReaderError, OSError) as exc:
            raise BagError(f"{self.path}: cannot read messages: {exc}") from None

    def deserialize(self, data: bytes, msgtype: str) -> Any:
        try:
            return self._reader.deserialize(data, msgtype)
        except (AnyReaderError, KeyError) as exc:
            raise BagTypeError(f"{self.path}: cannot decode a {msgtype} message: {exc}") from None

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def open_bag(
    path: Path | str,
    *,
    typestore: Typestore | None = None,
    allow_empty: bool = False,
    expected_types: Mapping[str, str] | None = None,
) -> BagReader:
    """Open a rosbag2 folder. ``typestore`` decodes types whose definitions are not embedded
    (default: Kilted + magbrake_msgs). ``expected_types`` (topic -> type) rejects wrong types
    on known topics. Raises BagError / BagTypeError naming the file."""
    path = Path(path)
    _check_folder(path)
    store = typestore if typestore is not None else magbrake_typestore()
    try:
        reader = AnyReader([path], default_typestore=store)
        reader.open()
    except (ReaderError, AnyReaderError) as exc:
        raise BagError(f"{_culprit(path)}: cannot open the bag: {_describe(exc)}") from None
    except (KeyError, ValueError, TypeError) as exc:  # malformed metadata.yaml
        raise BagError(f"{path / 'metadata.yaml'}: malformed bag metadata: {exc!r}") from None
    bag = BagReader(path, reader)
    try:
        _check_known_types(bag)
        if not allow_empty and bag.message_count == 0:
            raise BagError(f"{path}: the bag holds no messages.")
        if expected_types:
            bag.check_types(expected_types)
    except BaseException:
        bag.close()
        raise
    return bag


def _culprit(path: Path) -> Path:
    files = storage_files(path)
    return files[0] if len(files) == 1 else path


def _describe(exc: Exception) -> str:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    if "magic" in text or "footer" in text.lower() or "summary" in text.lower():
        text += " - truncated or corrupt (not finalised?)"
    return text


def _check_known_types(bag: BagReader) -> None:
    for conn in bag.connections:
        if conn.msgtype not in bag.typestore.fielddefs:
            raise BagTypeError(
                f"{bag.path}: topic {conn.topic} has unknown message type {conn.msgtype!r}: "
                "its definition is neither embedded in the bag nor a Kilted or magbrake type."
            )
