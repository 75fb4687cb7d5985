"""NI TDMS acquisition exports (LabVIEW, DIAdem, FlexLogger) -> :class:`~.table.Table`.

Columns are channels, named ``group/channel`` or, where the channel name is unique in the file,
bare ``channel``. A channel's ``unit_string`` property is checked against the mapping's unit.
Time is a channel (seconds, or a timestamp channel, read as seconds since the Unix epoch); if
the file has no channel of the mapped time column's name and the mapped channels are waveforms
(``wf_increment``), their time track is used (seconds from the waveform's start offset).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .table import AcquisitionError, Table, check_columns

__all__ = ["read_tdms_table"]


def read_tdms_table(path: Path, wanted: dict[str, str], time_column: str) -> Table:
    """The ``wanted`` channels (name -> what it is mapped to) of a TDMS file."""
    try:
        from nptdms import TdmsFile
    except ImportError:
        raise AcquisitionError(
            f"{path}: reading TDMS needs npTDMS (pip install npTDMS).") from None
    try:
        tdms = TdmsFile.read(path)
        channels = _channels(tdms)
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read: {exc.strerror or exc}.") from None
    except Exception as exc:  # npTDMS raises ValueError, KeyError, struct.error... on bad files
        raise AcquisitionError(f"{path}: not a readable TDMS file ({exc}).") from None
    data_wanted = {c: r for c, r in wanted.items() if c != time_column}
    check_columns(path, data_wanted, list(channels), what="channel")
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    if time_column not in channels:
        first = channels[next(iter(data_wanted))] if data_wanted else None
        if first is None or "wf_increment" not in first.properties:
            check_columns(path, {time_column: "time"}, list(channels), what="channel",
                          hint=" (no waveform channel to take the time from either)")
        columns[time_column] = np.asarray(first.time_track(), dtype=np.float64)
        units[time_column] = "s"
    for col in wanted:
        if col in columns:
            continue
        columns[col] = _values(path, col, channels[col])
        unit = str(channels[col].properties.get("unit_string", "")).strip()
        if channels[col].data.dtype.kind == "M":
            unit = "s"
        if unit:
            units[col] = unit
    return Table(path, columns, units=units)


def _channels(tdms: Any) -> dict[str, Any]:
    """Name -> channel: ``group/channel`` for all, bare names where unique."""
    out: dict[str, Any] = {}
    bare: dict[str, list[Any]] = {}
    for group in tdms.groups():
        for channel in group.channels():
            out[f"{group.name}/{channel.name}"] = channel
            bare.setdefault(channel.name, []).append(channel)
    unique = {name: found[0] for name, found in bare.items() if len(found) == 1}
    return {**unique, **out}


def _values(path: Path, col: str, channel: Any) -> np.ndarray:
    data = channel[:]
    if data.dtype.kind == "M":  # timestamps: seconds since the epoch
        return (data - np.datetime64(0, "ns")).astype("timedelta64[ns]").astype(np.int64) * 1e-9
    if data.dtype.kind not in "iuf":
        raise AcquisitionError(
            f"{path}: channel {col!r} holds {data.dtype} values, not numbers.")
    return np.asarray(data, dtype=np.float64)
