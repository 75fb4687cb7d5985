"""Reading the small CSV tables of a configuration (B-H curves, L(y), supply voltage)."""
from __future__ import annotations

from pathlib import Path

import numba
import numpy as np

from . import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .errors import ConfigError

__all__ = ["read_csv_table", "search_right"]


@numba.njit(cache=True, inline="always")
def search_right(nodes, x: float) -> int:
    """np.searchsorted(nodes, x, side="right") (NaN after every node, as numpy sorts it),
    written out: inside the compiled right-hand side a call to numpy's would keep numba
    from pruning the reference counts of every array the caller holds (see kernels.py)."""
    lo, hi = 0, nodes.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if x < nodes[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


def _is_comment(line: str) -> bool:
    stripped = line.strip()
    return not stripped or stripped.startswith("#")


def read_csv_table(path: Path, columns: tuple[str, ...], what: str, *,
                   increasing: str | tuple[str, ...], min_rows: int = 2) -> dict[str, np.ndarray]:
    """The named columns of a CSV with a header, checked: present, finite, at least
    ``min_rows`` rows, the column(s) ``increasing`` strictly increasing. Blank lines and lines
    starting with ``#`` (before the header or among the rows) are comments. Errors name the
    file and line."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    content = [k for k, line in enumerate(lines) if not _is_comment(line)]
    if not content:
        raise ConfigError(f"{path}: expected a header line with columns {', '.join(columns)}; "
                          "found no line that is not a comment")
    line_of_row = [k + 1 for k in content[1:]]  # file line number (from 1) of each data row
    try:
        data = np.genfromtxt([lines[k] for k in content], delimiter=",", names=True)
    except ValueError as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    names = data.dtype.names or ()
    missing = [c for c in columns if c not in names]
    if missing:
        raise ConfigError(f"{path}: line {content[0] + 1}: expected columns "
                          f"{', '.join(columns)}; found {list(names)}")
    table = {c: np.atleast_1d(np.asarray(data[c], dtype=float)) for c in columns}
    rows = table[columns[0]].size
    if rows < min_rows:
        raise ConfigError(f"{path}: expected at least {min_rows} rows, found {rows}")
    finite = np.logical_and.reduce([np.isfinite(v) for v in table.values()])
    if not np.all(finite):
        bad = int(np.nonzero(~finite)[0][0])
        raise ConfigError(f"{path}: line {line_of_row[bad]}: expected finite "
                          f"{' and '.join(columns)}, found NaN or inf")
    for name in (increasing,) if isinstance(increasing, str) else increasing:
        v = table[name]
        steps = np.diff(v)
        if np.any(steps <= 0):
            bad = int(np.nonzero(steps <= 0)[0][0])
            raise ConfigError(f"{path}: line {line_of_row[bad + 1]}: expected {name} strictly "
                              f"increasing, found {v[bad + 1]} after {v[bad]}")
    return table
