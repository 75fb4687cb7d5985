"""``magbrake bag recover``: rebuild a complete bag from an MCAP without summary, footer or
metadata.yaml: a recorder killed abruptly (its ``<bag>.partial`` folder), a truncated copy,
or a bare ``.mcap`` written by another tool.

Everything up to the last complete record is kept (with the recorder's bounded chunks: all
but at most the last chunk period of data); the source is left untouched.
"""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

from .errors import BagError
from .writer import PARTIAL_SUFFIX, BagWriter

__all__ = ["RecoveryReport", "find_mcap", "recover"]

_MAGIC = b"\x89MCAP0\r\n"  # the first 8 bytes of every MCAP file


class RecoveryReport(NamedTuple):
    source: Path
    destination: Path
    messages: int
    bytes_read: int  # offset [byte] after the last complete record
    bytes_total: int  # size of the source file [byte]
    complete: bool  # True if the source ended with a proper footer


def find_mcap(path: Path) -> Path:
    """The single MCAP file of ``path`` (a file, a bag folder or a recorder's .partial)."""
    if path.is_file():
        return path
    if not path.is_dir():
        raise BagError(f"{path}: no such file or folder.")
    found = sorted(path.glob("*.mcap")) or sorted(path.glob("*/*.mcap"))
    if not found:
        raise BagError(f"{path}: no MCAP file to recover.")
    if len(found) > 1:
        raise BagError(f"{path}: {len(found)} MCAP files (a split bag); recover rebuilds one "
                       f"file at a time: `magbrake bag recover {found[0]}`.")
    return found[0]


def default_destination(source: Path) -> Path:
    name = source.name
    if name.endswith(PARTIAL_SUFFIX):
        return source.with_name(name[: -len(PARTIAL_SUFFIX)])
    if source.is_file():
        return source.with_name(source.stem + "_recovered")
    return source.with_name(name + "_recovered")


def recover(source: Path | str, destination: Path | str | None = None) -> RecoveryReport:
    """Copy every complete message of ``source`` into a new bag at ``destination``."""
    source = Path(source)
    mcap_path = find_mcap(source)
    dest = Path(destination) if destination is not None else default_destination(source)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    count = 0
    complete = False
    total = mcap_path.stat().st_size
    store = get_typestore(Stores.EMPTY)
    with mcap_path.open("rb") as f:
        if f.read(len(_MAGIC)) != _MAGIC:
            raise BagError(f"{mcap_path}: not an MCAP file (it does not start with the MCAP "
                           "magic); nothing to recover.")
    with (mcap_path.open("rb") as f,
          BagWriter(dest, typestore=store, partial_suffix=".recovering") as out):
        reader = StreamReader(f, skip_magic=False, validate_crcs=False)
        good_offset = 8
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        raise BagError(f"{mcap_path}: message on undeclared channel "
                                       f"{record.channel_id}.")
                    _ensure_topic(out, store, channel, schemas, mcap_path)
                    out.write(channel.topic, record.log_time, record.data)
                    count += 1
                if type(record).__name__ == "Footer":
                    complete = True
                good_offset = f.tell()
        except (McapError, EOFError, ValueError, OSError, IndexError) as exc:
            _ = exc  # the tail after the last complete record is what a kill loses
        except Exception as exc:  # struct.error and friends from a torn record
            if type(exc).__module__ not in ("struct", "builtins"):
                raise
        if count == 0:
            raise BagError(
                f"{mcap_path}: no complete message found (read {good_offset} of {total} "
                "bytes); nothing to recover."
            )
    return RecoveryReport(mcap_path, dest, count, good_offset, total, complete)


def _ensure_topic(
    out: BagWriter, store, channel: Channel, schemas: dict[int, Schema], mcap_path: Path
) -> None:
    if channel.topic in out.counts:
        return
    schema = schemas.get(channel.schema_id)
    if schema is None or schema.encoding not in ("ros2msg", "ros2idl"):
        raise BagError(f"{mcap_path}: channel {channel.topic} has no ROS 2 schema; cannot recover.")
    text = schema.data.decode("utf-8")
    try:
        if schema.name not in store.fielddefs:
            store.register(get_types_from_msg(text, schema.name))
        rihs01 = store.hash_rihs01(schema.name)
    except TypesysError as exc:
        raise BagError(f"{mcap_path}: schema {schema.name}: {exc}") from None
    qos_text = channel.metadata.get("offered_qos_profiles", "")
    qos = parse_qos(qos_text) if qos_text else []
    out.add_topic(channel.topic, schema.name, qos=qos, msgdef=text, rihs01=rihs01)
