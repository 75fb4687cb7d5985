"""QoS between rclpy profiles and the rosbags records a bag stores (``offered_qos_profiles``).

Imports rclpy: only the nodes use it.
"""
from __future__ import annotations

from enum import Enum
from typing import Sequence, TypeVar

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from .topics import INFINITE_DURATION

__all__ = ["to_bag_qos", "to_rclpy_qos", "subscription_qos", "RECORD_DEPTH"]

RECORD_DEPTH = 10_000  # [messages] subscriber queue: 0.33 s of 30 kHz, absorbs write stalls
_INFINITE_NS = 0x7FFF_FFFF_FFFF_FFFF  # rmw's RMW_DURATION_INFINITE
_E = TypeVar("_E", bound=Enum)
_D = TypeVar("_D")


def _time(d: Duration) -> QosTime:
    ns = d.nanoseconds
    if ns >= _INFINITE_NS:
        return INFINITE_DURATION
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _by_name(enum: type[_E], value: object, default: _D) -> _E | _D:
    name = getattr(value, "name", str(value)).upper()
    return enum.__members__.get(name, default)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """The record a bag stores for a publisher's offered profile."""
    return Qos(
        history=_by_name(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=_by_name(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=_by_name(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=_by_name(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def to_rclpy_qos(recorded: Sequence[Qos], *, default_depth: int = 10) -> QoSProfile:
    """The profile a player offers for a topic recorded from ``recorded`` publishers' offers:
    reliable if every one was (or did not say), else best effort (which every subscriber of
    those publishers also accepted); transient-local likewise; keep-last with the deepest
    recorded depth (``default_depth`` when none says)."""
    if not recorded:
        return QoSProfile(depth=default_depth)

    def all_are(enum: type[_E], field: str, value: _E) -> bool:
        unsaid = (enum["UNKNOWN"], enum["SYSTEM_DEFAULT"])
        policies = [_by_name(enum, getattr(q, field), enum["UNKNOWN"]) for q in recorded]
        return all(p == value or p in unsaid for p in policies)

    reliable = all_are(ReliabilityPolicy, "reliability", ReliabilityPolicy.RELIABLE)
    latched = all_are(DurabilityPolicy, "durability", DurabilityPolicy.TRANSIENT_LOCAL) and any(
        _by_name(DurabilityPolicy, q.durability, None) == DurabilityPolicy.TRANSIENT_LOCAL
        for q in recorded)
    depth = max(q.depth for q in recorded)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth if depth > 0 else default_depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                    else DurabilityPolicy.VOLATILE))


def subscription_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """What the recorder requests so that it matches every publisher and loses nothing it can
    keep: reliable (keep all) if all publishers are, transient-local if all are, else best
    effort with a deep keep-last queue."""
    reliable = bool(offered) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    # Reliable: keep all, so a recorder that falls behind slows the publishers (DDS flow
    # control) instead of dropping; best effort cannot be slowed, so a deep queue absorbs.
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )
