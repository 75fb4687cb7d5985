"""A bag's instrument readings and commands as arrays on one time base.

The time base is the messages' header stamps when every reading carries one (the rig's
acquisition stamps each sample with its simulation or acquisition time), else the bag's log
time (receive time, or /clock time for a bag recorded with ``--use-sim-time``): a graph
recorded at wall time while it ran slower than real time lines up only by its stamps.
Commands and the sequence status use the same base as the readings. ``t_s`` [s] is relative
to ``t0_ns``, the first reading's or command's time, which the simulation's t = 0 is aligned
with; :meth:`Recording.from_sequence_start` moves t = 0 to the start of the rig's test
sequence when the bag has its status (latched, so a recorder that joined late still has it).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from magbrake_sim.nodes.topics import SEQUENCE_STATUS

from ..errors import ValidationError
from ..reader import open_bag
from ..topics import ACTUATOR_COMMAND, INSTRUMENTS, RIG_TOPIC_TYPES, SUPPLY_COMMAND

__all__ = ["Recording", "load_recording", "TIME_BASE_STAMPS", "TIME_BASE_LOG"]

TIME_BASE_STAMPS = "header stamps"
TIME_BASE_LOG = "bag log time"


@dataclass
class Recording:
    path: Path
    t0_ns: int
    t_s: np.ndarray  # (m,) reading times [s]
    ammeter_current_A: np.ndarray  # (m,)
    supply_voltage_V: np.ndarray  # (m,)
    load_cell_N: np.ndarray  # (m, n); NaN where a pad has no load cell
    gap_m: np.ndarray  # (m, n); NaN where a pad has no displacement transducer
    supply_command_t_s: np.ndarray | None = None  # (k,)
    supply_command_V: np.ndarray | None = None  # (k,)
    actuator_t_s: np.ndarray | None = None  # (k,)
    actuator_force_N: np.ndarray | None = None  # (k, n), +y pulls the pad off the rail
    # The test sequence's phases as its last status message lists them: [(t [s], phase)].
    sequence_phases: list[tuple[float, str]] | None = None
    sequence_start_s: float | None = None  # [s] the sequence's t = 0
    custom_data: dict[str, str] = field(default_factory=dict)
    time_base: str = TIME_BASE_LOG  # which times t_s are (TIME_BASE_STAMPS or TIME_BASE_LOG)
    log_time_base: str = "unknown"  # what the bag's log times are (custom_data time_base)

    @property
    def pads(self) -> int:
        return int(self.load_cell_N.shape[1])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0

    def from_sequence_start(self) -> "Recording":
        """The recording with t = 0 at the sequence's start, if that is earlier than its first
        message (a recorder started late), else itself."""
        shift = self.sequence_start_s
        if shift is None or shift >= 0:
            return self

        def moved(t: np.ndarray | None) -> np.ndarray | None:
            return None if t is None else t - shift

        return replace(self, t0_ns=self.t0_ns + int(round(shift * 1e9)), t_s=self.t_s - shift,
                       supply_command_t_s=moved(self.supply_command_t_s),
                       actuator_t_s=moved(self.actuator_t_s), sequence_start_s=0.0,
                       sequence_phases=[(t - shift, p) for t, p in self.sequence_phases or ()])

    def time_base_text(self) -> str:
        if self.time_base == TIME_BASE_STAMPS:
            return TIME_BASE_STAMPS
        return f"{TIME_BASE_LOG} ({self.log_time_base})"


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _use_stamps(rows: dict[str, list[tuple[int, Any]]]) -> bool:
    """Every reading stamped (the stamps increasing, a repeat aside; unstamped ones are all
    zero), and every other topic stamped too (else its times would be on another base)."""
    for topic, entries in rows.items():
        stamps = np.array([_stamp_ns(m) for _, m in entries], dtype=np.int64)
        if topic == INSTRUMENTS.name:
            if not (len(np.unique(stamps)) > 1 and np.all(np.diff(stamps) >= 0)):
                return False
        elif len(stamps) and not np.any(stamps > 0):
            return False
    return True


def _without_repeats(entries: list[tuple[int, Any]]) -> list[tuple[int, Any]]:
    """The messages in stamp order, each stamp once: a lockstep node re-sends a tick's
    message when the clock re-opens the tick, and a recorder keeps both copies."""
    seen: set[int] = set()
    out = []
    for entry in sorted(entries, key=lambda e: _stamp_ns(e[1])):
        stamp = _stamp_ns(entry[1])
        if stamp not in seen:
            seen.add(stamp)
            out.append(entry)
    return out


def load_recording(path: Path | str) -> Recording:
    """Read the rig topics of a bag; ValidationError if the readings are missing or unusable."""
    path = Path(path)
    with open_bag(path, expected_types=RIG_TOPIC_TYPES) as bag:
        listed = {t.name: t.count for t in bag.topics()}
        if INSTRUMENTS.name not in listed:
            raise ValidationError(
                f"{path}: no {INSTRUMENTS.name} topic: nothing to compare the models with "
                f"(topics: {', '.join(sorted(listed))}).")
        wanted = [t for t in (INSTRUMENTS.name, SUPPLY_COMMAND.name, ACTUATOR_COMMAND.name,
                              SEQUENCE_STATUS.name) if t in listed]
        rows: dict[str, list] = {t: [] for t in wanted}
        for conn, t_ns, raw in bag.messages(topics=wanted):
            rows[conn.topic].append((t_ns, bag.deserialize(raw, conn.msgtype)))
        custom = bag.custom_data
    readings = rows[INSTRUMENTS.name]
    if not readings:
        raise ValidationError(
            f"{path}: {INSTRUMENTS.name}: no readable messages (the bag lists "
            f"{listed[INSTRUMENTS.name]}; a topic without messages, or whose schema is "
            "missing, cannot be compared).")
    pads = ({len(m.load_cell_force_n) for _, m in readings}
            | {len(m.displacement_m) for _, m in readings})
    if len(pads) != 1:
        raise ValidationError(f"{path}: readings disagree on the number of pads ({sorted(pads)}).")
    stamped = _use_stamps(rows)
    if stamped:
        rows = {topic: _without_repeats(entries) if topic != SEQUENCE_STATUS.name else entries
                for topic, entries in rows.items()}
        readings = rows[INSTRUMENTS.name]

    def times(entries: list[tuple[int, Any]]) -> list[int]:
        return [_stamp_ns(m) if stamped else t for t, m in entries]

    starts = [min(times(r)) for name, r in rows.items() if r and name != SEQUENCE_STATUS.name]
    t0 = min(starts)
    status = rows.get(SEQUENCE_STATUS.name)
    origin = _sequence_origin_ns(times(status), [m for _, m in status]) if status else None

    def rel(stamps: list[int]) -> np.ndarray:
        return (np.asarray(stamps, dtype=np.int64) - t0) * 1e-9

    rec = Recording(
        path=path,
        t0_ns=t0,
        t_s=rel(times(readings)),
        ammeter_current_A=np.array([m.ammeter_current_a for _, m in readings], float),
        supply_voltage_V=np.array([m.supply_voltage_v for _, m in readings], float),
        load_cell_N=np.array([m.load_cell_force_n for _, m in readings], float),
        gap_m=np.array([m.displacement_m for _, m in readings], float),
        custom_data=custom,
        time_base=TIME_BASE_STAMPS if stamped else TIME_BASE_LOG,
        log_time_base=custom.get("time_base", "unknown"),
    )
    if supply := rows.get(SUPPLY_COMMAND.name):
        supply = sorted(zip(times(supply), [m for _, m in supply], strict=True),
                        key=lambda e: e[0])
        rec.supply_command_t_s = rel([t for t, _ in supply])
        rec.supply_command_V = np.array([m.supply_voltage_v for _, m in supply], float)
    if act := rows.get(ACTUATOR_COMMAND.name):
        act = sorted(zip(times(act), [m for _, m in act], strict=True), key=lambda e: e[0])
        forces = [np.asarray(m.force_n, float) for _, m in act]
        if any(len(f) != rec.pads for f in forces):
            raise ValidationError(
                f"{path}: {ACTUATOR_COMMAND.name}: force_n must have one value per pad "
                f"({rec.pads}), found lengths {sorted({len(f) for f in forces})}.")
        rec.actuator_t_s = rel([t for t, _ in act])
        rec.actuator_force_N = np.array(forces)
    if status and origin is not None:
        rec.sequence_phases = _phases(origin, [m for _, m in status], t0)
        rec.sequence_start_s = (origin - t0) * 1e-9
    if np.any(np.diff(rec.t_s) <= 0):
        raise ValidationError(f"{path}: reading times ({rec.time_base_text()}) do not increase "
                              "strictly.")
    return rec


def _sequence_origin_ns(times_ns: list[int], status: list[Any]) -> int | None:
    """Time [ns] of the sequence's t = 0 on the bag's base. Phase times count from it, and a
    status is stamped when its phase or detachments change, so it is the earliest (time -
    latest phase time) of the messages."""
    origins = [t - int(round(float(m.phase_time_s[-1]) * 1e9))
               for t, m in zip(times_ns, status, strict=True) if len(m.phase_time_s)]
    return min(origins) if origins else None


def _phases(origin_ns: int, status: list[Any], t0_ns: int) -> list[tuple[float, str]]:
    """The most complete status's phase log, on the recording's time base."""
    last = max(status, key=lambda m: len(m.phase_time_s))
    shift_s = (origin_ns - t0_ns) * 1e-9
    return [(float(t) + shift_s, str(p)) for t, p in zip(last.phase_time_s, last.phase_name,
                                                         strict=True)]
