"""CSV (and other delimited text) acquisition exports -> :class:`~.table.Table`.

- Encoding: a byte-order mark decides (UTF-8, UTF-16 LE/BE); without one, UTF-16 is recognised
  by its zero bytes, anything else is read as UTF-8. ``encoding`` forces one (e.g. ``cp1252``).
- Delimiter: ``,``, ``;`` or tab, the one that splits the header and the first rows into the
  same, largest number of fields; ``delimiter`` forces one.
- Decimal mark: ``.`` or ``,`` (test-centre exports with ``;`` often write ``0,5``); no
  thousands separators.
- Lines starting with ``#`` (comments, before the header or anywhere) and blank lines are
  skipped; errors name the line as numbered in the file.
"""
from __future__ import annotations

import codecs
import csv
from pathlib import Path
from typing import Callable

import numpy as np

from .table import AcquisitionError, Table, check_columns

__all__ = ["DELIMITERS", "read_csv_table"]

DELIMITERS = (",", ";", "\t")
_SNIFF_ROWS = 20  # data rows the delimiter must split like the header


def read_csv_table(
    path: Path,
    wanted: dict[str, str],
    *,
    delimiter: str | None = None,
    decimal: str = ".",
    encoding: str | None = None,
) -> Table:
    """The ``wanted`` columns (column -> what it is mapped to) of a delimited text file."""
    if decimal not in (".", ","):
        raise AcquisitionError(f"{path}: decimal mark {decimal!r}; allowed: '.', ','.")
    if delimiter is not None and (len(delimiter) != 1 or delimiter in "\"\r\n"):
        raise AcquisitionError(f"{path}: delimiter {delimiter!r}: expected one character "
                               "(',', ';', tab, ...).")
    if delimiter == decimal:
        raise AcquisitionError(f"{path}: the delimiter and the decimal mark are both "
                               f"{decimal!r}.")
    numbered = _lines(_decode(path, encoding))
    if not numbered:
        raise AcquisitionError(f"{path}: empty file (no header line).")
    try:
        if delimiter is None:
            delimiter = _sniff_delimiter(path, [text for _, text in numbered[: _SNIFF_ROWS + 1]],
                                         decimal)
        reader = csv.reader((text for _, text in numbered), delimiter=delimiter)
        rows, ends = [], []  # ends: the file's line number where each row ends
        for row in reader:
            rows.append(row)
            ends.append(numbered[reader.line_num - 1][0])
    except csv.Error as exc:
        raise AcquisitionError(f"{path}: not a readable CSV file ({exc}).") from None
    header = [c.strip() for c in rows[0]]
    body = rows[1:]
    if not body:
        raise AcquisitionError(f"{path}: no data rows after the header.")
    check_columns(path, wanted, header, where="the header",
                  hint=_numeric_header_hint(header, decimal))
    lines = np.array(ends[1:], dtype=np.int64)
    columns = {col: _parse(path, body, header.index(col), col, lines, decimal) for col in wanted}
    return Table(path, columns, lines=lines)


def _decode(path: Path, encoding: str | None) -> str:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read: {exc.strerror or exc}.") from None
    if encoding is None:
        encoding = _detect_encoding(data)
    try:
        text = data.decode(encoding)
    except LookupError:
        raise AcquisitionError(f"{path}: unknown encoding {encoding!r}.") from None
    except UnicodeDecodeError as exc:
        raise AcquisitionError(
            f"{path}: not {exc.encoding} text (byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); give its encoding with --encoding (e.g. cp1252, latin-1, "
            "utf-16).") from None
    return text.removeprefix("\ufeff")  # UTF-8's BOM, or one left by a forced encoding


def _detect_encoding(data: bytes) -> str:
    if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        return "utf-16"  # the BOM tells the byte order
    head = data[:2]
    if len(head) == 2 and head[1] == 0 and head[0] != 0:
        return "utf-16-le"  # ASCII text in UTF-16 without BOM: every other byte zero
    if len(head) == 2 and head[0] == 0 and head[1] != 0:
        return "utf-16-be"
    return "utf-8"


def _lines(text: str) -> list[tuple[int, str]]:
    """(1-based line number, line) of every line that is neither blank nor a comment."""
    return [(k, line) for k, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]


def _sniff_delimiter(path: Path, sample: list[str], decimal: str) -> str:
    best: tuple[bool, int, str] | None = None
    for d in DELIMITERS:
        if d == decimal:
            continue
        rows = list(csv.reader(sample, delimiter=d))
        width = len(rows[0])
        if width < 2:
            continue
        score = (all(len(r) == width for r in rows[1:]), width, d)
        if best is None or score[:2] > best[:2]:
            best = score
    if best is None:
        tried = ", ".join("tab" if d == "\t" else repr(d) for d in DELIMITERS if d != decimal)
        raise AcquisitionError(
            f"{path}: cannot tell the delimiter (tried {tried}: none splits the header); "
            "give it with --delimiter.")
    return best[2]


def _numeric_header_hint(header: list[str], decimal: str) -> str:
    try:
        for cell in header:
            float(cell.replace(decimal, "."))
    except ValueError:
        return ""
    return " (the first line holds numbers: is the header missing, or commented out by '#'?)"


def _parse(path: Path, body: list[list[str]], k: int, col: str, lines: np.ndarray,
           decimal: str) -> np.ndarray:
    cells = [row[k].strip() if k < len(row) else "" for row in body]
    number = float if decimal == "." else _decimal_comma
    try:
        return np.fromiter(map(number, cells), dtype=np.float64, count=len(cells))
    except ValueError:
        j = next(j for j, cell in enumerate(cells) if not _parses(number, cell))
    cell = cells[j]
    hint = ""
    if decimal == "." and "," in cell:
        hint = "; for decimal commas give --decimal ,"
    elif decimal == "," and "." in cell:
        hint = "; with --decimal , a '.' (thousands separator?) is not allowed"
    raise AcquisitionError(
        f"{path}: line {lines[j]}, column {col!r}: not a number ({cell!r}){hint}.")


def _decimal_comma(cell: str) -> float:
    if "." in cell:
        raise ValueError(cell)
    return float(cell.replace(",", "."))


def _parses(number: Callable[[str], float], cell: str) -> bool:
    try:
        number(cell)
    except ValueError:
        return False
    return True
