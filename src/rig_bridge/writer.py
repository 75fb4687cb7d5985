"""A bag writer that never overwrites and never leaves a corrupt bag behind.

The bag is written into ``<path>.partial/<name>/`` and renamed to ``<path>`` only once it is
complete (MCAP summary and footer, ``metadata.yaml``). MCAP chunks are closed, and flushed to
the operating system, every ``chunk_period_ns`` of wall time or ``chunk_bytes`` of data,
whichever comes first. So a writer killed abruptly (SIGKILL, OOM, power cut aside) leaves a
``.partial`` folder whose MCAP reads back completely up to the last closed chunk:

    data lost on an abrupt kill <= the messages written in the last ``chunk_period_ns``
                                   (default 0.1 s) and at most ``chunk_bytes`` (256 KiB)

``magbrake bag recover <path>.partial`` turns such a folder into a normal bag.

The partial folder also holds the writer's record (``.magbrake-writer``: pid, process start,
host, command), locked with ``flock`` while the writer runs. A partial whose writer no longer
runs is *stale*: a writer of regenerable output (``regenerable=True``: import, synth, recover,
whose source is still there) removes a stale partial of regenerable output and starts afresh;
a recording's partial (the only copy of its data) and any folder without the record are never
removed. Missing parent folders of the target are created (and removed again if the write is
aborted and they are still empty).

Timestamps are integer nanoseconds throughout.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, Iterator, Sequence

from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys.store import Typestore

from .errors import BagError, BagExistsError, BagTypeError
from .typestore import magbrake_typestore

__all__ = [
    "BagWriter", "PARTIAL_SUFFIX", "DEFAULT_CHUNK_PERIOD_NS", "DEFAULT_CHUNK_BYTES",
    "WRITER_RECORD", "Terminated", "sigterm_raises",
]

PARTIAL_SUFFIX = ".partial"
WRITER_RECORD = ".magbrake-writer"  # JSON record of the writing process, flock-ed while it runs
DEFAULT_CHUNK_PERIOD_NS = 100_000_000  # 0.1 s: the documented loss bound of an abrupt kill
DEFAULT_CHUNK_BYTES = 256 * 1024  # small enough that a chunk is lost cheaply, big for index


class Terminated(SystemExit):
    """SIGTERM arrived while :func:`sigterm_raises` was active (exit status 128 + 15)."""


@contextlib.contextmanager
def sigterm_raises() -> Iterator[None]:
    """While active, SIGTERM raises :class:`Terminated` in the main thread, so that open
    writers abort (their partial folders removed) instead of the process dying mid-write.
    Outside the main thread it changes nothing (signal handlers belong to the main thread)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    fired = False

    def handler(signum: int, frame: FrameType | None) -> None:
        nonlocal fired
        if not fired:  # once: a second SIGTERM must not interrupt the clean-up
            fired = True
            raise Terminated(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _process_start(pid: int) -> str | None:
    """Start time of process ``pid`` (clock ticks since boot, Linux) to tell a reused pid
    from the writer itself; None where /proc does not say."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]  # field 22 of proc(5), after "pid (comm)"


def _running(pid: int, start: str | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, another user's
    now = _process_start(pid)
    return start is None or now is None or now == start


def _claim_stale_partial(partial: Path, bag_name: str, regenerable: bool) -> int:
    """A file descriptor holding the lock of ``partial``'s writer record if the folder is a
    stale partial that may be removed; else BagExistsError saying why it stays."""
    refuse = f"{partial} exists already, not overwriting"
    record_path = partial / WRITER_RECORD
    try:
        fd = os.open(record_path, os.O_RDONLY)
    except OSError:
        raise BagExistsError(f"{refuse} (it has no writer record: not a partial of this "
                             "version's writers; remove it if it is not needed).") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise BagExistsError(f"{refuse}: a running writer holds it.") from None
        try:
            record = json.loads(record_path.read_text())
            pid, start, host = int(record["pid"]), record["start"], str(record["host"])
            was_regenerable, command = bool(record["regenerable"]), str(record["command"])
        except (OSError, ValueError, KeyError, TypeError):
            raise BagExistsError(f"{refuse} (its writer record is incomplete).") from None
        by = f"`{command}` (pid {pid} on {host})"
        if host != socket.gethostname():
            raise BagExistsError(f"{refuse}: written by {by}; cannot tell whether it still runs.")
        if _running(pid, start):
            raise BagExistsError(f"{refuse}: {by} is still running.")
        if not (was_regenerable and regenerable):
            raise BagExistsError(
                f"{refuse}: left by {by}, which no longer runs; get its data back with "
                f"`magbrake bag recover {partial}`, or remove the folder.")
        if {p.name for p in partial.iterdir()} - {WRITER_RECORD, bag_name}:
            raise BagExistsError(f"{refuse}: it holds files other than its writer's.")
    except BaseException:
        os.close(fd)
        raise
    return fd


def _check_parents(path: Path) -> None:
    """BagError if an existing ancestor of ``path`` is not a folder."""
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise BagError(f"{path}: {parent} is not a folder.")
            return


def _make_parents(path: Path) -> list[Path]:
    """Create the missing parent folders of ``path``; returns them, deepest first."""
    missing = []
    for parent in path.parents:
        if parent.is_dir():
            break
        missing.append(parent)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagError(f"{path}: cannot create the parent folder {path.parent}: "
                       f"{exc.strerror or exc}.") from None
    return missing


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:  # deepest first; a folder something else wrote into stays
        try:
            folder.rmdir()
        except OSError:
            return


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
        regenerable: bool = False,
    ) -> None:
        self.path = Path(path)
        self.partial_dir = self.path.with_name(self.path.name + partial_suffix)
        self.regenerable = regenerable
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(f"{self.path} exists already, not overwriting.")
        if self.partial_dir.exists() or self.partial_dir.is_symlink():
            lock = _claim_stale_partial(self.partial_dir, self.path.name, regenerable)
            os.close(lock)  # judged only; open() claims it again before removing it
        _check_parents(self.path)
        self.typestore = typestore if typestore is not None else magbrake_typestore()
        self.chunk_period_ns = int(chunk_period_ns)
        self.chunk_bytes = int(chunk_bytes)
        self.compress = compress
        self.custom_data = dict(custom_data or {})
        self.keep_partial = keep_partial
        self._writer: _Rosbag2Writer | None = None
        self._connections: dict[str, Connection] = {}
        self._lock_fd: int | None = None  # flock on the partial's writer record
        self._created_parents: list[Path] = []
        self.counts: dict[str, int] = {}

    # -- lifecycle -----------------------------------------------------------------------
    def open(self) -> BagWriter:
        self._created_parents = _make_parents(self.path)
        try:
            self._claim_partial()
        except BaseException:
            _remove_empty(self._created_parents)
            raise
        writer = _Rosbag2Writer(
            self.partial_dir / self.path.name, version=9, storage_plugin=StoragePlugin.MCAP
        )
        if self.compress:
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for key, value in self.custom_data.items():
            writer.set_custom_data(key, value)
        try:
            writer.open()
        except BaseException:
            self.abort()
            raise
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
        (self.partial_dir / WRITER_RECORD).unlink()
        self.partial_dir.rmdir()
        self._release_lock()
        return self.path

    def abort(self) -> None:
        """Drop what was written (the partial folder too, unless ``keep_partial``)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()
        if not self.keep_partial:
            # the bag before the record: a partial is never left without its writer's record
            shutil.rmtree(self.partial_dir / self.path.name, ignore_errors=True)
            shutil.rmtree(self.partial_dir, ignore_errors=True)
            _remove_empty(self._created_parents)
        self._release_lock()

    def _claim_partial(self) -> None:
        """Create the partial folder with this process's record, locked until close/abort."""
        partial = self.partial_dir
        try:
            partial.mkdir()
        except FileExistsError:
            stale = _claim_stale_partial(partial, self.path.name, self.regenerable)
            # moved aside first: the partial's name never shows a half-deleted folder
            trash = partial.with_name(f"{partial.name}.stale-{os.getpid()}-{time.time_ns()}")
            try:
                partial.rename(trash)
                shutil.rmtree(trash)
                partial.mkdir()
            except FileExistsError:
                raise BagExistsError(f"{partial} exists already, not overwriting.") from None
            except OSError as exc:
                raise BagError(f"{partial}: cannot remove this stale partial bag: "
                               f"{exc.strerror or exc}.") from None
            finally:
                os.close(stale)
        record = {
            "pid": os.getpid(), "start": _process_start(os.getpid()),
            "host": socket.gethostname(), "regenerable": self.regenerable,
            "command": " ".join(sys.argv),
        }
        try:
            fd = os.open(partial / WRITER_RECORD, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            shutil.rmtree(partial, ignore_errors=True)
            raise BagError(f"{partial}: cannot write: {exc.strerror or exc}.") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # released when this process ends
            os.write(fd, json.dumps(record).encode())
        except OSError as exc:
            os.close(fd)
            shutil.rmtree(partial, ignore_errors=True)
            raise BagError(f"{partial}: cannot write: {exc.strerror or exc}.") from None
        self._lock_fd = fd

    def _release_lock(self) -> None:
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)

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
