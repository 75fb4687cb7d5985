"""A bag writer that never overwrites and never leaves a corrupt bag behind.

The bag is written into ``<path>.partial/<name>/`` and renamed to ``<path>`` only once it is
complete (MCAP summary and footer, ``metadata.yaml``). MCAP chunks are closed, and flushed to
the operating system, every ``chunk_period_ns`` of wall time or ``chunk_bytes`` of data,
whichever comes first. So a writer killed abruptly (SIGKILL, OOM, power cut aside) leaves a
``.partial`` folder whose MCAP reads back completely up to the last closed chunk:

    data lost on an abrupt kill <= the messages written in the last ``chunk_period_ns``
                                   (default 0.1 s) and at most ``chunk_bytes`` (256 KiB)

``magbrake bag recover <path>.partial`` turns such a folder into a normal bag.
Timestamps are integer nanoseconds throughout.
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path
from types import TracebackType
from typing import Any, Sequence

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys.store import Typestore

from .errors import BagError, BagExistsError, BagTypeError
from .typestore import magbrake_typestore

__all__ = ["BagWriter", "PARTIAL_SUFFIX", "DEFAULT_CHUNK_PERIOD_NS", "DEFAULT_CHUNK_BYTES"]

PARTIAL_SUFFIX = ".partial"
DEFAULT_CHUNK_PERIOD_NS = 100_000_000  # 0.1 s: the documented loss bound of an abrupt kill
DEFAULT_CHUNK_BYTES = 256 * 1024  # small enough that a chunk is lost cheaply, big for index


class _BoundedMcapWriter(McapWriter):
    """rosbags' MCAP storage with chunks closed by age or size and flushed when closed."""

    chunk_period_ns: int = DEFAULT_CHUNK_PERIOD_NS
    chunk_bytes: int = DEFAULT_CHUNK_BYTES
    _chunk_opened_ns: int = 0

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        if not self.chunk.msgs:
            self._chunk_opened_ns = time.monotonic_ns()
        super().write(connection, timestamp, data)  # closes by itself at 1 MiB
        if self.chunk.bio.tell() >= self.chunk_bytes:
            self.close_chunk()

    def close_chunk(self) -> None:
        super().close_chunk()
        self.bio.flush()  # a closed chunk must survive a kill of this process

    def flush_due(self, now_ns: int) -> bool:
        """Close the open chunk if it is older than the period; True if one was closed."""
        if self.chunk.msgs and now_ns - self._chunk_opened_ns >= self.chunk_period_ns:
            self.close_chunk()
            return True
        return False


class _Rosbag2Writer(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _BoundedMcapWriter}


class BagWriter:
    """Context manager writing one rosbag2 bag (MCAP storage, definitions embedded).

    ``path`` must not exist. On a clean exit the bag appears at ``path`` complete; on an
    exception the partial folder is removed unless ``keep_partial``.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        typestore: Typestore | None = None,
        chunk_period_ns: int = DEFAULT_CHUNK_PERIOD_NS,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        compress: bool = False,
        custom_data: dict[str, str] | None = None,
        keep_partial: bool = False,
        partial_suffix: str = PARTIAL_SUFFIX,
    ) -> None:
        self.path = Path(path)
        self.partial_dir = self.path.with_name(self.path.name + partial_suffix)
        for existing in (self.path, self.partial_dir):
            if existing.exists():
                raise BagExistsError(f"{existing} exists already, not overwriting.")
        if not self.path.parent.is_dir():
            raise BagError(f"{self.path}: parent folder {self.path.parent} does not exist.")
        self.typestore = typestore if typestore is not None else magbrake_typestore()
        self.chunk_period_ns = int(chunk_period_ns)
        self.chunk_bytes = int(chunk_bytes)
        self.compress = compress
        self.custom_data = dict(custom_data or {})
        self.keep_partial = keep_partial
        self._writer: _Rosbag2Writer | None = None
        self._connections: dict[str, Connection] = {}
        self.counts: dict[str, int] = {}

    # -- lifecycle -----------------------------------------------------------------------
    def open(self) -> BagWriter:
        try:
            self.partial_dir.mkdir()
        except FileExistsError:
            raise BagExistsError(f"{self.partial_dir} exists already, not overwriting.") from None
        writer = _Rosbag2Writer(
            self.partial_dir / self.path.name, version=9, storage_plugin=StoragePlugin.MCAP
        )
        if self.compress:
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        writer.open()
        storage = writer.storage
        assert isinstance(storage, _BoundedMcapWriter)
        storage.chunk_period_ns = self.chunk_period_ns
        storage.chunk_bytes = self.chunk_bytes
        self._writer = writer
        return self

    def close(self) -> Path:
        """Finalise (summary, footer, metadata.yaml) and move the bag to ``path``."""
        writer = self._require_open()
        try:
            writer.close()
        except (WriterError, OSError) as exc:
            raise BagError(f"{self.partial_dir}: could not finalise the bag: {exc}") from None
        self._writer = None
        if self.path.exists():  # appeared while recording: keep both, overwrite nothing
            raise BagExistsError(
                f"{self.path} appeared while writing, not overwriting; the complete bag is "
                f"in {self.partial_dir / self.path.name}."
            )
        (self.partial_dir / self.path.name).rename(self.path)
        self.partial_dir.rmdir()
        return self.path

    def abort(self) -> None:
        """Drop what was written (the partial folder too, unless ``keep_partial``)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()
        if not self.keep_partial:
            shutil.rmtree(self.partial_dir, ignore_errors=True)

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # -- writing -------------------------------------------------------------------------
    def add_topic(
        self,
        topic: str,
        msgtype: str,
        *,
        qos: Sequence[Qos] = (),
        msgdef: str | None = None,
        rihs01: str | None = None,
    ) -> Connection:
        """Register a topic; its definition comes from ``msgdef`` or else the type store."""
        writer = self._require_open()
        if topic in self._connections:
            return self._connections[topic]
        if msgdef is None and msgtype not in self.typestore.fielddefs:
            raise BagTypeError(
                f"{self.path}: topic {topic}: unknown message type {msgtype!r} "
                "(not in the Kilted types nor in magbrake_msgs)."
            )
        try:
            conn = writer.add_connection(
                topic,
                msgtype,
                typestore=self.typestore,
                msgdef=msgdef,
                rihs01=rihs01,
                offered_qos_profiles=list(qos),
            )
        except WriterError as exc:
            raise BagError(f"{self.path}: topic {topic}: {exc}") from None
        self._connections[topic] = conn
        self.counts[topic] = 0
        return conn

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Write one CDR-serialised message received at ``timestamp_ns`` [ns]."""
        writer = self._require_open()
        try:
            conn = self._connections[topic]
        except KeyError:
            raise BagError(f"{self.path}: topic {topic} was not added before writing.") from None
        writer.write(conn, int(timestamp_ns), data)
        self.counts[topic] += 1

    def write_message(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Serialise a rosbags message object with the type store and write it."""
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f"{self.path}: topic {topic} was not added before writing.")
        self.write(topic, timestamp_ns, self.typestore.serialize_cdr(msg, conn.msgtype))

    def flush_due(self, now_ns: int | None = None) -> bool:
        """Close the open chunk if older than the chunk period (call it from a timer)."""
        writer = self._require_open()
        storage = writer.storage
        assert isinstance(storage, _BoundedMcapWriter)
        return storage.flush_due(time.monotonic_ns() if now_ns is None else now_ns)

    def _require_open(self) -> _Rosbag2Writer:
        if self._writer is None:
            raise BagError(f"{self.path}: the bag is not open for writing.")
        return self._writer
