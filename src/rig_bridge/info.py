"""``magbrake bag info``: what a bag holds (topics, types, counts, duration, rates)."""
from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

from .reader import open_bag

__all__ = ["TopicInfo", "BagInfo", "bag_info", "format_info"]


class TopicInfo(NamedTuple):
    name: str
    msgtype: str
    count: int
    first_ns: int  # receive time of the first message [ns]
    last_ns: int  # receive time of the last message [ns]
    rate_hz: float  # mean rate (count - 1) / (last - first); 0 for fewer than 2 messages
    reliability: str  # of the first offered QoS profile, "" if the bag does not say


class BagInfo(NamedTuple):
    path: Path
    storage: str
    start_ns: int
    end_ns: int
    message_count: int
    topics: list[TopicInfo]
    custom_data: dict[str, str]

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


def bag_info(path: Path | str) -> BagInfo:
    """Summarise a bag; per-topic first/last times come from one pass over the messages."""
    with open_bag(path) as bag:
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        for conn, t_ns, _ in bag.messages():
            first.setdefault(conn.topic, t_ns)
            last[conn.topic] = t_ns
        topics = []
        for t in bag.topics():
            t0, t1 = first.get(t.name, 0), last.get(t.name, 0)
            rate = (t.count - 1) / ((t1 - t0) * 1e-9) if t.count > 1 and t1 > t0 else 0.0
            rel = t.qos[0].reliability.name.lower() if t.qos else ""
            topics.append(TopicInfo(t.name, t.msgtype, t.count, t0, t1, rate, rel))
        return BagInfo(
            bag.path, bag.storage, bag.start_ns, bag.end_ns, bag.message_count, topics,
            bag.custom_data,
        )


def format_info(info: BagInfo) -> str:
    """Text in the manner of ``ros2 bag info``."""
    lines = [
        f"Bag:          {info.path}",
        f"Storage:      {info.storage}",
        f"Duration:     {info.duration_s:.6f} s",
        f"Start:        {info.start_ns} ns",
        f"End:          {info.end_ns} ns",
        f"Messages:     {info.message_count}",
    ]
    for key, value in sorted(info.custom_data.items()):
        lines.append(f"Custom data:  {key}={value}")
    lines.append("Topics:")
    width = max((len(t.name) for t in info.topics), default=0)
    for t in info.topics:
        lines.append(
            f"  {t.name:<{width}}  {t.msgtype}  count={t.count}  rate={t.rate_hz:.3f} Hz"
            + (f"  qos={t.reliability}" if t.reliability else "")
        )
    return "\n".join(lines)
