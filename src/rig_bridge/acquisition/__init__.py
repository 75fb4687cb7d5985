"""Acquisition exports of a test centre (CSV, MATLAB ``.mat``, NI TDMS) -> bags on the rig's
topics. Reading the file is the only per-format part (``csv_table``, ``mat_table``,
``tdms_table``: each returns a :class:`Table` of the mapped columns); the mapping, the unit
conversion, the checks and the messages are shared (``mapping``, ``convert``).
"""
from __future__ import annotations

from pathlib import Path

from .convert import import_table
from .csv_table import read_csv_table
from .mapping import FIELDS, UNITS, ColumnMap, Mapping, load_mapping, parse_column_option, si_unit
from .table import AcquisitionError, Table

__all__ = [
    "FIELDS", "FORMATS", "UNITS", "AcquisitionError", "ColumnMap", "Mapping", "Table",
    "format_of", "import_acquisition", "import_table", "load_mapping", "parse_column_option",
    "read_table", "si_unit",
]

FORMATS = ("csv", "mat", "tdms")
_SUFFIXES = {".csv": "csv", ".txt": "csv", ".tsv": "csv", ".mat": "mat", ".tdms": "tdms"}
_MAGIC = ((b"MATLAB", "mat"), (b"TDSm", "tdms"))  # first bytes of v5+ MAT and TDMS files


def format_of(path: Path) -> str:
    """The format of ``path``: by suffix, else by its first bytes, else CSV."""
    by_suffix = _SUFFIXES.get(path.suffix.lower())
    if by_suffix:
        return by_suffix
    try:
        with path.open("rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read: {exc.strerror or exc}.") from None
    return next((fmt for magic, fmt in _MAGIC if head.startswith(magic)), "csv")


def read_table(
    path: Path | str,
    mapping: Mapping,
    *,
    format: str | None = None,
    delimiter: str | None = None,
    decimal: str = ".",
    encoding: str | None = None,
) -> Table:
    """The mapped columns of an acquisition file; the text options apply to CSV only."""
    path = Path(path)
    if not path.is_file():
        raise AcquisitionError(f"{path}: no such file.")
    fmt = format or format_of(path)
    if fmt not in FORMATS:
        raise AcquisitionError(f"{path}: format {fmt!r}; allowed: {', '.join(FORMATS)}.")
    wanted = mapping.wanted()
    if fmt == "csv":
        return read_csv_table(path, wanted, delimiter=delimiter, decimal=decimal,
                              encoding=encoding)
    given = [name for name, value in (("--delimiter", delimiter), ("--encoding", encoding),
                                      ("--decimal", None if decimal == "." else decimal))
             if value is not None]
    if given:
        raise AcquisitionError(f"{path}: {', '.join(given)}: options of CSV files, but this "
                               f"file is read as {fmt}.")
    if fmt == "mat":
        from .mat_table import read_mat_table

        return read_mat_table(path, wanted)
    from .tdms_table import read_tdms_table

    return read_tdms_table(path, wanted, mapping.time_column)


def import_acquisition(
    path: Path | str,
    out: Path | str,
    mapping: Mapping,
    *,
    format: str | None = None,
    delimiter: str | None = None,
    decimal: str = ".",
    encoding: str | None = None,
    custom_data: dict[str, str] | None = None,
) -> dict[str, int]:
    """Convert an acquisition file into a bag at ``out`` (never overwritten; missing parent
    folders are created); returns topic -> message count."""
    path = Path(path)
    mapping.check(str(path))
    table = read_table(path, mapping, format=format, delimiter=delimiter, decimal=decimal,
                       encoding=encoding)
    meta = {"source": f"import-{format or format_of(path)}", **(custom_data or {})}
    return import_table(table, out, mapping, custom_data=meta)
