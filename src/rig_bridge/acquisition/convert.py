"""A :class:`~.table.Table` and its :class:`~.mapping.Mapping` -> a bag on the rig's topics.

The part every format shares: units stated by the file against the mapping, finite values,
strictly increasing time, conversion to SI and the messages. One row becomes one
``InstrumentReadings`` on the instrument topic, plus, when the mapping names command columns,
a ``SupplyCommand`` and an ``ActuatorCommand`` (the recording's own commands, which
``magbrake validate`` drives the models with). Per-pad channels map to a list of columns
(pad 1 first); pads without a column read NaN (not measured).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..topics import ACTUATOR_COMMAND, INSTRUMENTS, SUPPLY_COMMAND, bag_qos
from ..typestore import magbrake_typestore
from ..writer import BagWriter
from .mapping import FIELDS, UNITS, Mapping
from .table import AcquisitionError, Table

__all__ = ["import_table", "si_columns", "times_ns"]


def times_ns(table: Table, mapping: Mapping) -> np.ndarray:
    """Bag time [ns] of every row, from the mapped time column."""
    t = table.columns[mapping.time_column]
    steps = np.diff(t)
    if np.any(steps <= 0):
        j = int(np.argmax(steps <= 0)) + 1
        raise AcquisitionError(
            f"{table.source}: {table.row(j)}: time {t[j]:g} {mapping.time_unit} does not "
            f"increase (previous {t[j - 1]:g}); time must increase strictly.")
    scale_ns = round(UNITS["time"][mapping.time_unit] * 1e9)  # ns per time unit (exact)
    if mapping.time_base == "absolute":
        return table.time_origin_ns + np.round(t * scale_ns).astype(np.int64)
    # relative: keep integer arithmetic exact at epoch offsets
    return mapping.start_ns + np.round((t - t[0]) * scale_ns).astype(np.int64)


def si_columns(table: Table, mapping: Mapping) -> dict[str, np.ndarray]:
    """Field -> values in SI: (rows,) for a scalar field, (rows, pads) for a per-pad one with
    NaN for pads without a column."""
    _check_units(table, mapping)
    for col in mapping.wanted():
        bad = ~np.isfinite(table.columns[col])
        if bad.any():
            j = int(np.argmax(bad))
            raise AcquisitionError(f"{table.source}: {table.row(j)}, column {col!r}: "
                                   f"{table.columns[col][j]} is not a finite number.")
    rows = len(table.columns[mapping.time_column])
    si: dict[str, np.ndarray] = {}
    for name, cmap in mapping.fields.items():
        factor = UNITS[FIELDS[name][0]][cmap.unit]
        data = np.stack([table.columns[c] * factor for c in cmap.columns], axis=1)
        if FIELDS[name][1]:
            full = np.full((rows, mapping.pads), np.nan)
            full[:, : data.shape[1]] = data
            si[name] = full
        else:
            si[name] = data[:, 0]
    return si


def _check_units(table: Table, mapping: Mapping) -> None:
    """A unit the file states must be the mapping's, where both are units of the quantity
    (a file's unit outside the known names is left to the mapping)."""
    expected = {mapping.time_column: ("time", mapping.time_unit, "--time-unit")}
    for name, cmap in mapping.fields.items():
        for col in cmap.columns:
            expected.setdefault(col, (FIELDS[name][0], cmap.unit, f"--column {name}=...:UNIT"))
    for col, stated in table.units.items():
        quantity, unit, option = expected[col]
        if stated in UNITS[quantity] and stated != unit:
            raise AcquisitionError(
                f"{table.source}: column {col!r} is in {stated} (the file says so), the "
                f"mapping reads it as {unit}; give the unit with {option}.")


def import_table(
    table: Table,
    out: Path | str,
    mapping: Mapping,
    *,
    custom_data: dict[str, str] | None = None,
) -> dict[str, int]:
    """Write the bag; returns topic -> message count. Never overwrites ``out``."""
    stamps_ns = times_ns(table, mapping)
    si = si_columns(table, mapping)
    store = magbrake_typestore()
    T = store.types
    meta = {"source_file": table.source.name, **(custom_data or {})}
    with BagWriter(out, typestore=store, custom_data=meta, regenerable=True) as bag:
        for topic, present in ((INSTRUMENTS, True), (SUPPLY_COMMAND, "supply_command_v" in si),
                               (ACTUATOR_COMMAND, "actuator_force_n" in si)):
            if present:
                bag.add_topic(topic.name, topic.type, qos=[bag_qos(topic.qos)])
        nan_pads = np.full((len(stamps_ns), mapping.pads), np.nan)
        load_cell_n = si.get("load_cell_force_n", nan_pads)
        displacement_m = si.get("displacement_m", nan_pads)
        # +y pulls off the rail; a pad without a column is not pulled
        pull_n = np.nan_to_num(si["actuator_force_n"]) if "actuator_force_n" in si else None
        for j, t_ns in enumerate(stamps_ns.tolist()):
            header = T["std_msgs/msg/Header"](stamp=_stamp(T, t_ns), frame_id="rail")
            readings = T[INSTRUMENTS.type](
                header=header,
                sequence=j,
                ammeter_current_a=_scalar(si, "ammeter_current_a", j),
                supply_voltage_v=_scalar(si, "supply_voltage_v", j),
                load_cell_force_n=load_cell_n[j],
                displacement_m=displacement_m[j],
            )
            bag.write_message(INSTRUMENTS.name, t_ns, readings)
            if "supply_command_v" in si:
                cmd = T[SUPPLY_COMMAND.type](
                    header=T["std_msgs/msg/Header"](stamp=_stamp(T, t_ns), frame_id=""),
                    supply_voltage_v=float(si["supply_command_v"][j]))
                bag.write_message(SUPPLY_COMMAND.name, t_ns, cmd)
            if pull_n is not None:
                act = T[ACTUATOR_COMMAND.type](header=header, force_n=pull_n[j])
                bag.write_message(ACTUATOR_COMMAND.name, t_ns, act)
        return dict(bag.counts)


def _scalar(si: dict[str, np.ndarray], name: str, j: int) -> float:
    return float(si[name][j]) if name in si else math.nan


def _stamp(T: Any, t_ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
