"""What a format's reader hands to the conversion: the mapped columns of one file as numbers."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Collection

import numpy as np

from ..errors import CsvImportError

__all__ = ["AcquisitionError", "Table", "check_columns"]


class AcquisitionError(CsvImportError):
    """An acquisition file (CSV, MATLAB, TDMS) cannot be converted: unreadable, a column
    missing, a value not a finite number, time not increasing, columns of unequal length."""


@dataclass
class Table:
    """Columns of one acquisition file, in the file's own units (floats, one value per row).

    ``lines`` holds, per row, its line number in the file (text formats); without it rows are
    named by their 1-based sample number. ``units`` holds the unit a file states for a column
    (a TDMS channel's ``unit_string``), checked against the mapping's. ``time_origin_ns`` is
    the Unix time [ns] of time value 0 when the reader kept a timestamp column exact by
    making it relative (a float cannot hold epoch nanoseconds).
    """

    source: Path
    columns: dict[str, np.ndarray]
    lines: np.ndarray | None = None
    units: dict[str, str] = field(default_factory=dict)
    time_origin_ns: int = 0

    def row(self, j: int) -> str:
        """How an error names row ``j`` (0-based): ``line 12`` or ``sample 11``."""
        return f"line {int(self.lines[j])}" if self.lines is not None else f"sample {j + 1}"

    def __post_init__(self) -> None:
        lengths = {name: len(v) for name, v in self.columns.items()}
        if len(set(lengths.values())) > 1:
            listed = ", ".join(f"{name} {n}" for name, n in lengths.items())
            raise AcquisitionError(
                f"{self.source}: the mapped columns differ in length ({listed} samples).")
        if not lengths or not next(iter(lengths.values())):
            raise AcquisitionError(f"{self.source}: no data rows.")


def check_columns(source: Path, wanted: dict[str, str], available: Collection[str], *,
                  what: str = "column", where: str = "the file", hint: str = "") -> None:
    """AcquisitionError naming the first mapped column the file does not have."""
    for col, role in wanted.items():
        if col not in available:
            listed = ", ".join(available) if available else "nothing"
            raise AcquisitionError(
                f"{source}: {what} {col!r} (mapped to {role}) not found; {where} has: "
                f"{listed}.{hint}")
