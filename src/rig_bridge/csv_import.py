"""``magbrake bag import-csv``: a rig acquisition export (CSV) to a bag on the rig's topics.

One CSV row becomes one ``InstrumentReadings`` message on the instrument topic, plus, when the
mapping names command columns, a ``SupplyCommand`` and an ``ActuatorCommand`` (the recording's
own commands, which ``magbrake validate`` drives the models with). Per-pad channels map to a
list of columns (pad 1 first); pads without a column read NaN (not measured).

The mapping (YAML, or built from command-line options) names, per field, the column and its
unit; the time column's unit is ``s`` or ``ms`` and its base ``relative`` (time since the start
of the acquisition, placed at ``start_ns``) or ``absolute`` (Unix epoch).
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import CsvImportError
from .topics import ACTUATOR_COMMAND, INSTRUMENTS, SUPPLY_COMMAND, bag_qos
from .typestore import magbrake_typestore
from .writer import BagWriter

__all__ = ["UNITS", "ColumnMap", "CsvMapping", "import_csv", "load_mapping"]

# Unit name -> factor to SI, per quantity. Names are what acquisition exports use.
UNITS: dict[str, dict[str, float]] = {
    "current": {"A": 1.0, "mA": 1e-3, "kA": 1e3},
    "voltage": {"V": 1.0, "mV": 1e-3, "kV": 1e3},
    "force": {"N": 1.0, "daN": 10.0, "kN": 1e3},
    "length": {"m": 1.0, "mm": 1e-3, "um": 1e-6},
    "time": {"s": 1.0, "ms": 1e-3},
}
# Bag field -> (quantity, per pad?)
FIELDS: dict[str, tuple[str, bool]] = {
    "ammeter_current_a": ("current", False),
    "supply_voltage_v": ("voltage", False),
    "load_cell_force_n": ("force", True),
    "displacement_m": ("length", True),
    "supply_command_v": ("voltage", False),  # command: supply voltage set-point
    "actuator_force_n": ("force", True),  # command: pull on each pad along +y
}
INSTRUMENT_FIELDS = ("ammeter_current_a", "supply_voltage_v", "load_cell_force_n", "displacement_m")


@dataclass
class ColumnMap:
    """Columns of one bag field (one for a scalar, one per pad for a per-pad field) and unit."""

    columns: list[str]
    unit: str


@dataclass
class CsvMapping:
    time_column: str = "time"
    time_unit: str = "s"  # "s" | "ms"
    time_base: str = "relative"  # "relative" | "absolute"
    start_ns: int = 0  # bag time [ns] of relative time 0
    pads: int = 10
    fields: dict[str, ColumnMap] = field(default_factory=dict)

    def check(self, where: str) -> None:
        if self.time_unit not in UNITS["time"]:
            raise CsvImportError(f"{where}: time unit {self.time_unit!r}; allowed: s, ms.")
        if self.time_base not in ("relative", "absolute"):
            raise CsvImportError(
                f"{where}: time base {self.time_base!r}; allowed: relative, absolute.")
        if self.pads < 1:
            raise CsvImportError(f"{where}: pads must be >= 1, got {self.pads}.")
        for name, cmap in self.fields.items():
            if name not in FIELDS:
                raise CsvImportError(
                    f"{where}: unknown field {name!r}; allowed: {', '.join(FIELDS)}.")
            quantity, per_pad = FIELDS[name]
            if cmap.unit not in UNITS[quantity]:
                raise CsvImportError(
                    f"{where}: field {name}: unit {cmap.unit!r}; allowed: "
                    f"{', '.join(UNITS[quantity])}.")
            if not per_pad and len(cmap.columns) != 1:
                raise CsvImportError(f"{where}: field {name} takes one column.")
            if per_pad and not 1 <= len(cmap.columns) <= self.pads:
                raise CsvImportError(f"{where}: field {name} takes 1 to {self.pads} columns.")
        if not any(f in self.fields for f in INSTRUMENT_FIELDS):
            raise CsvImportError(f"{where}: the mapping names no instrument column.")


def load_mapping(path: Path | str) -> CsvMapping:
    """Read a mapping YAML::

        time: {column: t, unit: ms, base: relative, start_ns: 0}
        pads: 10
        fields:
          ammeter_current_a: {column: I, unit: A}
          load_cell_force_n: {columns: [F1], unit: kN}
    """
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise CsvImportError(f"{path}: cannot read the mapping: {exc}") from None
    try:
        t = raw.get("time", {})
        fields = {
            name: ColumnMap(list(spec["columns"]) if "columns" in spec else [spec["column"]],
                            str(spec.get("unit", _si_unit(name))))
            for name, spec in (raw.get("fields") or {}).items()
        }
        mapping = CsvMapping(
            time_column=str(t.get("column", "time")), time_unit=str(t.get("unit", "s")),
            time_base=str(t.get("base", "relative")), start_ns=int(t.get("start_ns", 0)),
            pads=int(raw.get("pads", 10)), fields=fields,
        )
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise CsvImportError(f"{path}: malformed mapping ({exc!r}).") from None
    mapping.check(str(path))
    return mapping


def _si_unit(name: str) -> str:
    return next(iter(UNITS[FIELDS[name][0]])) if name in FIELDS else ""


def _read_columns(csv_path: Path, mapping: CsvMapping) -> dict[str, np.ndarray]:
    try:
        with csv_path.open(newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CsvImportError(f"{csv_path}: cannot read: {exc}") from None
    if not rows or not any(cell.strip() for cell in rows[0]):
        raise CsvImportError(f"{csv_path}: empty file (no header line).")
    header = [c.strip() for c in rows[0]]
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    if not body:
        raise CsvImportError(f"{csv_path}: no data rows after the header.")
    wanted = {mapping.time_column: "time"}
    for name, cmap in mapping.fields.items():
        for col in cmap.columns:
            wanted.setdefault(col, name)
    out: dict[str, np.ndarray] = {}
    for col, role in wanted.items():
        if col not in header:
            raise CsvImportError(
                f"{csv_path}: column {col!r} (mapped to {role}) not found; the header has: "
                f"{', '.join(header)}.")
        k = header.index(col)
        values = np.empty(len(body))
        for j, row in enumerate(body):
            cell = row[k].strip() if k < len(row) else ""
            try:
                values[j] = float(cell)
            except ValueError:
                raise CsvImportError(
                    f"{csv_path}: line {j + 2}, column {col!r}: not a number ({cell!r}).") from None
            if not math.isfinite(values[j]):
                raise CsvImportError(
                    f"{csv_path}: line {j + 2}, column {col!r}: {cell!r} is not a finite number.")
        out[col] = values
    return out


def _times_ns(csv_path: Path, t: np.ndarray, mapping: CsvMapping) -> np.ndarray:
    steps = np.diff(t)
    if np.any(steps <= 0):
        j = int(np.argmax(steps <= 0)) + 1
        raise CsvImportError(
            f"{csv_path}: line {j + 2}: time {t[j]:g} {mapping.time_unit} does not increase "
            f"(previous {t[j - 1]:g}); time must increase strictly.")
    scale_ns = round(UNITS["time"][mapping.time_unit] * 1e9)  # ns per time unit (exact)
    if mapping.time_base == "absolute":
        return np.round(t * scale_ns).astype(np.int64)
    # relative: keep integer arithmetic exact at epoch offsets
    return mapping.start_ns + np.round((t - t[0]) * scale_ns).astype(np.int64)


def import_csv(
    csv_path: Path | str,
    out: Path | str,
    mapping: CsvMapping,
    *,
    custom_data: dict[str, str] | None = None,
) -> dict[str, int]:
    """Convert; returns topic -> message count. Never overwrites ``out``."""
    csv_path = Path(csv_path)
    mapping.check(str(csv_path))
    cols = _read_columns(csv_path, mapping)
    stamps_ns = _times_ns(csv_path, cols[mapping.time_column], mapping)
    n = mapping.pads
    si: dict[str, np.ndarray] = {}  # field -> (rows,) or (rows, pads) in SI, NaN = not measured
    for name, cmap in mapping.fields.items():
        factor = UNITS[FIELDS[name][0]][cmap.unit]
        data = np.stack([cols[c] * factor for c in cmap.columns], axis=1)
        if FIELDS[name][1]:
            full = np.full((len(stamps_ns), n), np.nan)
            full[:, : data.shape[1]] = data
            si[name] = full
        else:
            si[name] = data[:, 0]
    store = magbrake_typestore()
    T = store.types
    meta = {"source": "import-csv", "source_file": csv_path.name, **(custom_data or {})}
    with BagWriter(out, typestore=store, custom_data=meta) as bag:
        bag.add_topic(INSTRUMENTS.name, INSTRUMENTS.type, qos=[bag_qos(INSTRUMENTS.qos)])
        if "supply_command_v" in si:
            bag.add_topic(SUPPLY_COMMAND.name, SUPPLY_COMMAND.type, qos=[bag_qos(SUPPLY_COMMAND.qos)])
        if "actuator_force_n" in si:
            bag.add_topic(
                ACTUATOR_COMMAND.name, ACTUATOR_COMMAND.type, qos=[bag_qos(ACTUATOR_COMMAND.qos)])
        nan_pads = np.full(n, np.nan)
        for j, t_ns in enumerate(stamps_ns.tolist()):
            header = T["std_msgs/msg/Header"](stamp=_stamp(T, t_ns), frame_id="rail")
            readings = T[INSTRUMENTS.type](
                header=header,
                sequence=j,
                ammeter_current_a=_scalar(si, "ammeter_current_a", j),
                supply_voltage_v=_scalar(si, "supply_voltage_v", j),
                load_cell_force_n=si["load_cell_force_n"][j] if "load_cell_force_n" in si else nan_pads,
                displacement_m=si["displacement_m"][j] if "displacement_m" in si else nan_pads,
            )
            bag.write_message(INSTRUMENTS.name, t_ns, readings)
            if "supply_command_v" in si:
                cmd = T[SUPPLY_COMMAND.type](
                    header=T["std_msgs/msg/Header"](stamp=_stamp(T, t_ns), frame_id=""),
                    supply_voltage_v=float(si["supply_command_v"][j]))
                bag.write_message(SUPPLY_COMMAND.name, t_ns, cmd)
            if "actuator_force_n" in si:
                # +y pulls off the rail; a pad without a column is not pulled
                force = np.nan_to_num(si["actuator_force_n"][j])
                act = T[ACTUATOR_COMMAND.type](header=header, force_n=force)
                bag.write_message(ACTUATOR_COMMAND.name, t_ns, act)
        return dict(bag.counts)


def _scalar(si: dict[str, np.ndarray], name: str, j: int) -> float:
    return float(si[name][j]) if name in si else math.nan


def _stamp(T: Any, t_ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
