"""Which columns of an acquisition file feed which bag field, in which unit; and the time base.

One mapping serves every format (CSV, MATLAB, TDMS): it names columns (a CSV header, a MATLAB
variable or struct field, a TDMS channel) and leaves reading the file to the format's reader.
The time column's unit is ``s`` or ``ms`` and its base ``relative`` (time since the start of the
acquisition, placed at ``start_ns``) or ``absolute`` (Unix epoch).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .table import AcquisitionError

__all__ = [
    "FIELDS", "INSTRUMENT_FIELDS", "UNITS", "ColumnMap", "Mapping", "load_mapping",
    "parse_column_option", "si_unit",
]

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


def si_unit(name: str) -> str:
    """The SI unit name of bag field ``name`` ("" for an unknown field)."""
    return next(iter(UNITS[FIELDS[name][0]])) if name in FIELDS else ""


@dataclass
class ColumnMap:
    """Columns of one bag field (one for a scalar, one per pad for a per-pad field) and unit."""

    columns: list[str]
    unit: str


@dataclass
class Mapping:
    time_column: str = "time"
    time_unit: str = "s"  # "s" | "ms"
    time_base: str = "relative"  # "relative" | "absolute"
    start_ns: int = 0  # bag time [ns] of relative time 0
    pads: int = 10
    fields: dict[str, ColumnMap] = field(default_factory=dict)

    def check(self, where: str) -> None:
        if self.time_unit not in UNITS["time"]:
            raise AcquisitionError(f"{where}: time unit {self.time_unit!r}; allowed: s, ms.")
        if self.time_base not in ("relative", "absolute"):
            raise AcquisitionError(
                f"{where}: time base {self.time_base!r}; allowed: relative, absolute.")
        if self.pads < 1:
            raise AcquisitionError(f"{where}: pads must be >= 1, got {self.pads}.")
        for name, cmap in self.fields.items():
            if name not in FIELDS:
                raise AcquisitionError(
                    f"{where}: unknown field {name!r}; allowed: {', '.join(FIELDS)}.")
            quantity, per_pad = FIELDS[name]
            if cmap.unit not in UNITS[quantity]:
                raise AcquisitionError(
                    f"{where}: field {name}: unit {cmap.unit!r}; allowed: "
                    f"{', '.join(UNITS[quantity])}.")
            if not per_pad and len(cmap.columns) != 1:
                raise AcquisitionError(f"{where}: field {name} takes one column.")
            if per_pad and not 1 <= len(cmap.columns) <= self.pads:
                raise AcquisitionError(f"{where}: field {name} takes 1 to {self.pads} columns.")
        if not any(f in self.fields for f in INSTRUMENT_FIELDS):
            raise AcquisitionError(f"{where}: the mapping names no instrument column.")

    def wanted(self) -> dict[str, str]:
        """Column -> what it is mapped to (``time`` or the first field naming it)."""
        out = {self.time_column: "time"}
        for name, cmap in self.fields.items():
            for col in cmap.columns:
                out.setdefault(col, name)
        return out


def load_mapping(path: Path | str) -> Mapping:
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
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise AcquisitionError(f"{path}: cannot read the mapping: {exc}") from None
    try:
        t = raw.get("time", {})
        fields = {
            name: ColumnMap(list(spec["columns"]) if "columns" in spec else [spec["column"]],
                            str(spec.get("unit", si_unit(name))))
            for name, spec in (raw.get("fields") or {}).items()
        }
        mapping = Mapping(
            time_column=str(t.get("column", "time")), time_unit=str(t.get("unit", "s")),
            time_base=str(t.get("base", "relative")), start_ns=int(t.get("start_ns", 0)),
            pads=int(raw.get("pads", 10)), fields=fields,
        )
    except (AttributeError, KeyError, TypeError, ValueError) as exc:
        raise AcquisitionError(f"{path}: malformed mapping ({exc!r}).") from None
    mapping.check(str(path))
    return mapping


def parse_column_option(item: str, where: str) -> tuple[str, ColumnMap]:
    """``FIELD=COL[,COL...][:UNIT]`` (the command line's ``--column``) -> (field, ColumnMap).

    The unit follows the last ``:``, so column names may not contain one."""
    name, sep, rest = item.partition("=")
    cols, _, unit = rest.rpartition(":") if ":" in rest else (rest, "", "")
    columns = [c.strip() for c in cols.split(",") if c.strip()]
    if not sep or not name.strip() or not columns:
        raise AcquisitionError(f"{where}: --column {item!r}: expected FIELD=COL[,COL...][:UNIT].")
    name = name.strip()
    return name, ColumnMap(columns, unit.strip() or si_unit(name))
