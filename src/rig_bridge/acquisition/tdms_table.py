"""NI TDMS acquisition exports (LabVIEW, DIAdem, FlexLogger) -> :class:`~.table.Table`.

Columns are channels, named ``group/channel`` or, where the channel name is unique in the file,
bare ``channel``. A channel's ``unit_string`` property is checked against the mapping's unit.
Time is a channel (seconds, or a timestamp channel: bag time is then its Unix time); if
the file has no channel of the mapped time column's name and the mapped channels are waveforms
(``wf_increment``), the first one's time track is used (seconds from its start offset).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .table import AcquisitionError, Table, check_columns

__all__ = ["read_tdms_table"]

_TDMS_EPOCH_S = 2_082_844_800  # TDMS time 0 (1904-01-01 UTC) before the Unix epoch [s]


def read_tdms_table(path: Path, wanted: dict[str, str], time_column: str) -> Table:
    """The ``wanted`` channels (name -> what it is mapped to) of a TDMS file."""
    try:
        from nptdms import TdmsFile
    except ImportError:
        raise AcquisitionError(
            f"{path}: reading TDMS needs npTDMS (pip install npTDMS).") from None
    try:
        tdms = TdmsFile.read(path, raw_timestamps=True)  # exact, not truncated to 1 us
        channels = _channels(tdms)
    except OSError as exc:
        raise AcquisitionError(f"{path}: cannot read: {exc.strerror or exc}.") from None
    except Exception as exc:  # npTDMS raises ValueError, KeyError, struct.error... on bad files
        raise AcquisitionError(f"{path}: not a readable TDMS file ({exc}).") from None
    data_wanted = {c: r for c, r in wanted.items() if c != time_column}
    check_columns(path, data_wanted, list(channels), what="channel")
    columns: dict[str, np.ndarray] = {}
    units: dict[str, str] = {}
    origin_ns = 0
    if time_column not in channels:
        waveform = next((channels[c] for c in data_wanted
                         if "wf_increment" in channels[c].properties), None)
        if waveform is None:
            check_columns(path, {time_column: "time"}, list(channels), what="channel",
                          hint=" (no waveform channel to take the time from either)")
        else:
            columns[time_column] = np.asarray(waveform.time_track(), dtype=np.float64)
            units[time_column] = "s"
    for col in wanted:
        if col in columns:
            continue
        data = channels[col][:]
        unit = str(channels[col].properties.get("unit_string", "")).strip()
        if data.dtype.names == ("second_fractions", "seconds"):  # timestamps
            ns = _unix_ns(data)  # as seconds after the first one, exact in a float
            first_ns = int(ns[0]) if len(ns) else 0
            if col == time_column:
                origin_ns = first_ns
            columns[col] = (ns - first_ns) * 1e-9
            unit = "s"
        elif data.dtype.kind in "iuf":
            columns[col] = np.asarray(data, dtype=np.float64)
        else:
            raise AcquisitionError(
                f"{path}: channel {col!r} holds {data.dtype} values, not numbers.")
        if unit:
            units[col] = unit
    return Table(path, columns, units=units, time_origin_ns=origin_ns)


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


def _unix_ns(data: Any) -> np.ndarray:
    """Unix time [ns] of TDMS timestamps (seconds since 1904 and 2**-64 s fractions), rounded
    to the nearest nanosecond."""
    fraction_ns = np.round(data["second_fractions"].astype(np.float64) * (1e9 / 2.0**64))
    seconds = data["seconds"].astype(np.int64) - _TDMS_EPOCH_S
    return seconds * 1_000_000_000 + fraction_ns.astype(np.int64)
