"""A bag's instrument readings and commands as arrays on one time base.

Time ``t_s`` [s] is relative to ``t0_ns``, the receive time of the bag's first reading or
command, which the simulation's t = 0 is aligned with.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import ValidationError
from ..reader import open_bag
from ..topics import ACTUATOR_COMMAND, INSTRUMENTS, RIG_TOPIC_TYPES, SUPPLY_COMMAND

__all__ = ["Recording", "load_recording"]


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
    custom_data: dict[str, str] = field(default_factory=dict)

    @property
    def pads(self) -> int:
        return int(self.load_cell_N.shape[1])

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0


def load_recording(path: Path | str) -> Recording:
    """Read the rig topics of a bag; ValidationError if the readings are missing or unusable."""
    path = Path(path)
    with open_bag(path, expected_types=RIG_TOPIC_TYPES) as bag:
        names = {t.name for t in bag.topics()}
        if INSTRUMENTS.name not in names:
            raise ValidationError(
                f"{path}: no {INSTRUMENTS.name} topic: nothing to compare the models with "
                f"(topics: {', '.join(sorted(names))}).")
        wanted = [t for t in (INSTRUMENTS.name, SUPPLY_COMMAND.name, ACTUATOR_COMMAND.name)
                  if t in names]
        rows: dict[str, list] = {t: [] for t in wanted}
        for conn, t_ns, raw in bag.messages(topics=wanted):
            rows[conn.topic].append((t_ns, bag.deserialize(raw, conn.msgtype)))
        custom = bag.custom_data
    readings = rows[INSTRUMENTS.name]
    pads = {len(m.load_cell_force_n) for _, m in readings} | {len(m.displacement_m) for _, m in readings}
    if len(pads) != 1:
        raise ValidationError(f"{path}: readings disagree on the number of pads ({sorted(pads)}).")
    starts = [r[0][0] for r in rows.values() if r]
    t0 = min(starts)

    def rel(stamps: list[int]) -> np.ndarray:
        return (np.asarray(stamps, dtype=np.int64) - t0) * 1e-9

    rec = Recording(
        path=path,
        t0_ns=t0,
        t_s=rel([t for t, _ in readings]),
        ammeter_current_A=np.array([m.ammeter_current_a for _, m in readings], float),
        supply_voltage_V=np.array([m.supply_voltage_v for _, m in readings], float),
        load_cell_N=np.array([m.load_cell_force_n for _, m in readings], float),
        gap_m=np.array([m.displacement_m for _, m in readings], float),
        custom_data=custom,
    )
    if supply := rows.get(SUPPLY_COMMAND.name):
        rec.supply_command_t_s = rel([t for t, _ in supply])
        rec.supply_command_V = np.array([m.supply_voltage_v for _, m in supply], float)
    if act := rows.get(ACTUATOR_COMMAND.name):
        forces = [np.asarray(m.force_n, float) for _, m in act]
        if any(len(f) != rec.pads for f in forces):
            raise ValidationError(
                f"{path}: {ACTUATOR_COMMAND.name}: force_n must have one value per pad "
                f"({rec.pads}), found lengths {sorted({len(f) for f in forces})}.")
        rec.actuator_t_s = rel([t for t, _ in act])
        rec.actuator_force_N = np.array(forces)
    if np.any(np.diff(rec.t_s) <= 0):
        raise ValidationError(f"{path}: reading receive times do not increase strictly.")
    return rec
