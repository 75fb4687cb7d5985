"""``magbrake bag info``: what a bag holds (storage, compression, topics, types, counts,
duration, rates), answered from the storage's summary and indexes without reading a message
(an MCAP file with a summary section; sqlite3 counts in SQL). An empty bag is shown as empty."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from .reader import is_service_event, open_bag

__all__ = ["TopicInfo", "BagInfo", "bag_info", "format_info"]


class TopicInfo(NamedTuple):
    name: str
    msgtype: str
    count: int  # type: ignore[assignment]  # shadows tuple.count; the name is API
    first_ns: int  # receive time of the first message [ns]
    last_ns: int  # receive time of the last message [ns]
    rate_hz: float  # mean rate (count - 1) / (last - first); 0 for fewer than 2 messages
    reliability: str  # of the first offered QoS profile, "" if the bag does not say
    service_event: bool  # a /<service>/_service_event topic (not played by default)


class BagInfo(NamedTuple):
    path: Path
    storage: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[TopicInfo]
    custom_data: dict[str, str]
    compression: str = ""  # rosbag2's: "" or e.g. "zstd (file)"
    chunk_compression: str = ""  # of the MCAP chunks: "zstd", "lz4", "none"; "" if unknown
    files: int = 1  # storage files (a split bag has several)
    metadata_version: int = 0
    warnings: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


def bag_info(path: Path | str) -> BagInfo:
    """Summarise a bag from its summary and indexes (no message is decoded)."""
    with open_bag(path, decode=False, allow_empty=True) as bag:
        times = bag.topic_times()
        topics = []
        for t in bag.topics():
            t0, t1 = times.get(t.name, (0, 0))
            rate = (t.count - 1) / ((t1 - t0) * 1e-9) if t.count > 1 and t1 > t0 else 0.0
            rel = t.qos[0].reliability.name.lower() if t.qos else ""
            topics.append(TopicInfo(t.name, t.msgtype, t.count, t0, t1, rate, rel,
                                    is_service_event(t.name)))
        return BagInfo(
            bag.path, bag.storage, bag.start_ns, bag.end_ns, bag.message_count, topics,
            bag.custom_data, bag.compression, bag.chunk_compression, len(bag.files),
            bag.metadata_version, tuple(bag.warnings),
        )


def format_info(info: BagInfo) -> str:
    """Text in the manner of ``ros2 bag info``."""
    storage = info.storage + (f", {info.files} files (split)" if info.files > 1 else "")
    lines = [
        f"Bag:          {info.path}",
        f"Storage:      {storage}",
        f"Compression:  {info.compression or 'none'}" + (
            f" (MCAP chunks: {info.chunk_compression})" if info.chunk_compression else ""),
    ]
    if info.message_count == 0:
        lines.append("Messages:     0 (the bag is empty)")
    else:
        lines += [
            f"Duration:     {info.duration_s:.6f} s",
            f"Start:        {info.start_ns} ns",
            f"End:          {info.end_ns} ns",
            f"Messages:     {info.message_count}",
        ]
    for key, value in sorted(info.custom_data.items()):
        lines.append(f"Custom data:  {key}={value}")
    lines.append("Topics:" if info.topics else "Topics:       none")
    width = max((len(t.name) for t in info.topics), default=0)
    for t in info.topics:
        lines.append(
            f"  {t.name:<{width}}  {t.msgtype}  count={t.count}  rate={t.rate_hz:.3f} Hz"
            + (f"  qos={t.reliability}" if t.reliability else "")
            + ("  (service events: not played unless --include-service-events)"
               if t.service_event else "")
        )
    lines += [f"Warning:      {w}" for w in info.warnings]
    return "\n".join(lines)
