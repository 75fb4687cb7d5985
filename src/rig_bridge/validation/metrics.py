"""Comparison measures: per channel RMSE, maximum error and correlation; per detachment the
peak value and peak time errors (the paper's Figs 16-17 window, 0.35 s around a detachment).

Pure numpy on arrays already on the recording's time base. Times [s], SI values.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["ChannelMetrics", "Peak", "channel_metrics", "find_detachments", "peak_in",
           "pull_start_from_load_cell", "WINDOW_BEFORE_S", "WINDOW_AFTER_S"]

WINDOW_BEFORE_S = 0.10  # [s] analysis window before a detachment ...
WINDOW_AFTER_S = 0.25  # [s] ... and after it: 0.35 s in all, as the paper's
MIN_SPACING_S = 0.2  # [s] two detachments are at least this far apart
RAMP_FIT_BAND = (0.1, 0.9)  # [1] part of the pull ramp (start to detachment force) fitted
MIN_RAMP_SAMPLES = 5  # [1] fewer samples on the ramp: no pull start from the load cell


class ChannelMetrics(NamedTuple):
    rmse: float
    max_abs_error: float
    correlation: float  # Pearson; NaN when either side is constant
    samples: int


class Peak(NamedTuple):
    t_s: float
    value: float


def channel_metrics(measured: np.ndarray, simulated: np.ndarray) -> ChannelMetrics:
    """Over the samples where both are finite."""
    ok = np.isfinite(measured) & np.isfinite(simulated)
    m, s = measured[ok], simulated[ok]
    if m.size == 0:
        return ChannelMetrics(math.nan, math.nan, math.nan, 0)
    err = s - m
    if m.size > 1 and np.std(m) > 0 and np.std(s) > 0:
        corr = float(np.corrcoef(m, s)[0, 1])
    else:
        corr = math.nan
    return ChannelMetrics(float(np.sqrt(np.mean(err**2))), float(np.max(np.abs(err))), corr,
                          int(m.size))


def find_detachments(t_s: np.ndarray, gap_m: np.ndarray | None, current_A: np.ndarray,
                     *, gap_threshold_m: float) -> list[float]:
    """Times [s] the pad left the rail: upward crossings of the gap threshold [m] (the rig
    configuration's ``sequence.detachment_gap_m``; re-armed below half of it). Without a
    usable gap: the prominent peaks of the current."""
    if gap_m is not None and np.isfinite(gap_m).sum() > 1:
        times: list[float] = []
        armed = True
        for t, g in zip(t_s, gap_m, strict=True):
            if not np.isfinite(g):
                continue
            if armed and g > gap_threshold_m:
                times.append(float(t))
                armed = False
            elif not armed and g < 0.5 * gap_threshold_m:
                armed = True
        return times
    from scipy.signal import find_peaks

    finite = np.isfinite(current_A)
    if finite.sum() < 3:
        return []
    span = float(np.nanmax(current_A) - np.nanmin(current_A))
    dt = float(np.median(np.diff(t_s))) if len(t_s) > 1 else 1.0
    peaks, _ = find_peaks(np.nan_to_num(current_A), prominence=0.2 * span,
                          distance=max(1, int(MIN_SPACING_S / dt)))
    return [float(t_s[k]) for k in peaks]


def peak_in(t_s: np.ndarray, values: np.ndarray, start_s: float, stop_s: float) -> Peak | None:
    """The maximum of ``values`` within [start, stop]; None if no finite sample there."""
    sel = (t_s >= start_s) & (t_s <= stop_s) & np.isfinite(values)
    if not sel.any():
        return None
    k = int(np.argmax(np.where(sel, values, -np.inf)))
    return Peak(float(t_s[k]), float(values[k]))


def pull_start_from_load_cell(t_s: np.ndarray, load_N: np.ndarray, first_detachment_s: float,
                              *, pull_start_N: float, pull_rate_N_per_s: float,
                              lag_s: float = 0.0) -> float | None:
    """Start [s] of the first force-controlled pull: where the sequence's ramp
    (``pull_start_N`` + ``pull_rate_N_per_s`` (t - start)) lies on the load cell's ramp before
    the first detachment, by least squares over the ramp between 10 % and 90 % of the way
    from the start force to the detachment force (with the slope known, the mean of
    t - (F - F0) / rate), less the load cell's lag ``lag_s`` [s] (a first-order low-pass
    delays a ramp by its time constant). Averaging over the ramp's samples makes it
    insensitive to the noise. None without a ramp."""
    before = np.isfinite(load_N) & (t_s < first_detachment_s)
    if before.sum() < MIN_RAMP_SAMPLES:
        return None
    peak = float(np.max(load_N[before]))
    span = peak - pull_start_N
    if span <= 0:
        return None
    lo, hi = (pull_start_N + f * span for f in RAMP_FIT_BAND)
    k_peak = int(np.argmax(np.where(before, load_N, -np.inf)))
    # the ramp: the run of samples ending at the peak that stays above the band's bottom
    k_lo = k_peak
    while k_lo > 0 and np.isfinite(load_N[k_lo - 1]) and load_N[k_lo - 1] > lo:
        k_lo -= 1
    sel = np.arange(k_lo, k_peak + 1)
    sel = sel[load_N[sel] < hi]
    if len(sel) < MIN_RAMP_SAMPLES:
        return None
    starts = t_s[sel] - (load_N[sel] - pull_start_N) / pull_rate_N_per_s
    return float(np.mean(starts) - lag_s)
