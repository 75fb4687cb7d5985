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


def read_csv_table(path: Path, columns: tuple[str, ...], what: str, *, increasing: str,
                   min_rows: int = 2) -> dict[str, np.ndarray]:
    """The named columns of a CSV with a header, checked: present, finite, at least
    ``min_rows`` rows, column ``increasing`` strictly increasing. Errors name the file and line."""
    path = Path(path)
    try:
        data = np.genfromtxt(path, delimiter=",", names=True)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    names = data.dtype.names or ()
    missing = [c for c in columns if c not in names]
    if missing:
        raise ConfigError(f"{path}: expected columns {', '.join(columns)}; found {list(names)}")
    table = {c: np.atleast_1d(np.asarray(data[c], dtype=float)) for c in columns}
    rows = table[columns[0]].size
    if rows < min_rows:
        raise ConfigError(f"{path}: expected at least {min_rows} rows, found {rows}")
    finite = np.logical_and.reduce([np.isfinite(v) for v in table.values()])
    if not np.all(finite):
        bad = int(np.nonzero(~finite)[0][0])
        raise ConfigError(f"{path}: line {bad + 2}: expected finite {' and '.join(columns)}, "
                          f"found NaN or inf")
    steps = np.diff(table[increasing])
    if np.any(steps <= 0):
        bad = int(np.nonzero(steps <= 0)[0][0])
        v = table[increasing]
        raise ConfigError(f"{path}: line {bad + 3}: expected {increasing} strictly increasing, "
                          f"found {v[bad + 1]} after {v[bad]}")
    return table
