"""MATLAB ``.mat`` acquisition exports -> :class:`~.table.Table`.

Columns are vectors of equal length: top-level variables (``save('acq.mat', 't', 'I')``) or the
fields of a struct, named ``S.field`` (``save('acq.mat', '-struct'...)`` gives variables;
``save('acq.mat', 'S')`` a struct); when the file holds a single struct its fields may also be
named bare. Versions 4 to 7 are read by scipy; version 7.3 is HDF5 and needs h5py, which is
used if installed and otherwise named in the error.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .table import AcquisitionError, Table, check_columns

__all__ = ["read_mat_table"]

_V73 = 2  # major version scipy reports for an HDF5-based (v7.3) MAT file


def read_mat_table(path: Path, wanted: dict[str, str]) -> Table:
    """The ``wanted`` columns (name -> what it is mapped to) of a MAT file."""
    from scipy.io import loadmat, matlab

    try:
        with path.open("rb") as f:
            major, _ = matlab.matfile_version(f)
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read: {exc.strerror or exc}.") from None
    except (ValueError, TypeError, matlab.MatReadError) as exc:
        raise AcquisitionError(f"{path}: not a MATLAB file ({exc}).") from None
    if major == _V73:
        variables = _load_v73(path)
    else:
        try:
            raw = loadmat(path, squeeze_me=True, simplify_cells=True)
        except Exception as exc:  # scipy raises ValueError, TypeError, OSError, zlib.error...
            raise AcquisitionError(f"{path}: cannot read the MATLAB file: {exc}.") from None
        variables = {k: v for k, v in raw.items() if not k.startswith("__")}
    candidates = _flatten(variables)
    vectors = {name: v for name, v in candidates.items() if _is_vector(v)}
    for col in wanted:
        if col in candidates and col not in vectors:
            raise AcquisitionError(
                f"{path}: {col!r} is {_describe(candidates[col])}, not a vector of samples.")
    check_columns(path, wanted, list(vectors), what="variable")
    return Table(path, {col: np.asarray(vectors[col], dtype=np.float64).ravel()
                        for col in wanted})


def _flatten(variables: dict[str, Any]) -> dict[str, Any]:
    """Variable name -> value, with a struct's fields as ``S.field`` (and bare when the file
    holds one struct only)."""
    out: dict[str, Any] = {}
    for name, value in variables.items():
        if isinstance(value, dict):
            for key, sub in value.items():
                out[f"{name}.{key}"] = sub
                if len(variables) == 1:
                    out.setdefault(key, sub)
        else:
            out[name] = value
    return out


def _is_vector(value: Any) -> bool:
    if not isinstance(value, np.ndarray) or value.dtype.kind not in "iuf":
        return False
    return value.ndim == 1 or (value.ndim == 2 and 1 in value.shape)


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        shape = "x".join(str(n) for n in value.shape) or "scalar"
        return f"a {shape} {value.dtype} array"
    if isinstance(value, (int, float)):
        return "a scalar"
    if isinstance(value, str):
        return "text"
    return f"a {type(value).__name__}"


def _load_v73(path: Path) -> dict[str, Any]:
    try:
        import h5py
    except ImportError:
        raise AcquisitionError(
            f"{path}: a MATLAB v7.3 (HDF5) file; reading it needs h5py, which is not "
            "installed (pip install h5py), or save it with save(..., '-v7').") from None
    out: dict[str, Any] = {}
    try:
        with h5py.File(path, "r") as f:
            for name, obj in f.items():
                if name.startswith("#"):  # MATLAB's reference store
                    continue
                if isinstance(obj, h5py.Group):
                    out[name] = {key: _h5_array(sub) for key, sub in obj.items()
                                 if isinstance(sub, h5py.Dataset)}
                elif isinstance(obj, h5py.Dataset):
                    out[name] = _h5_array(obj)
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read the MATLAB v7.3 file: {exc}.") from None
    return out


def _h5_array(dataset: Any) -> Any:
    matlab_class = dataset.attrs.get("MATLAB_class", b"")
    if matlab_class == b"char":
        return ""  # text, as scipy gives it for v7
    if matlab_class == b"cell":
        return []  # references into '#refs#', as scipy gives a list
    return np.asarray(dataset[()]).T  # MATLAB writes column-major: shapes come transposed
