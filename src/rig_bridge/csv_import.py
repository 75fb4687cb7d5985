"""``magbrake bag import-csv``: a rig acquisition export (CSV) to a bag on the rig's topics.

The CSV entry point of :mod:`rig_bridge.acquisition`, which also reads MATLAB ``.mat`` and NI
TDMS files with the same mapping (see there for the mapping, the units and the time base, and
:mod:`rig_bridge.acquisition.csv_table` for delimiters, decimal commas and encodings).
"""
from __future__ import annotations

from pathlib import Path

from .acquisition import UNITS, ColumnMap, import_acquisition, load_mapping
from .acquisition import Mapping as CsvMapping

__all__ = ["UNITS", "ColumnMap", "CsvMapping", "import_csv", "load_mapping"]


def import_csv(
    csv_path: Path | str,
    out: Path | str,
    mapping: CsvMapping,
    *,
    delimiter: str | None = None,
    decimal: str = ".",
    encoding: str | None = None,
    custom_data: dict[str, str] | None = None,
) -> dict[str, int]:
    """Convert; returns topic -> message count. Never overwrites ``out``."""
    return import_acquisition(csv_path, out, mapping, format="csv", delimiter=delimiter,
                              decimal=decimal, encoding=encoding, custom_data=custom_data)
