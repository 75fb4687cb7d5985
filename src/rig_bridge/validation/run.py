"""``magbrake validate``: drive the in-process simulation with a recording's commands and
compare the simulated instrument readings with the recorded ones.

Drive modes:
- ``commands``: supply voltage and actuator force per pad from the recording's command topics
  (linear interpolation between commands). The core's simulated load cell reads the actuator
  force it is given, so in this mode force errors show command versus measured load cell;
  the models differ in current, gap and when their pads let go.
- ``sequence``: supply voltage from the recording; the actuator force from the configured test
  sequence (the rig's force control, emulated, closed loop), so each model finds its own
  detachment force and its pad follows the sequence's position control after it. The pull
  starts when the recording's does: at the recorded sequence status's first ``pull`` phase,
  else at the start of the load cell's ramp (a line fitted to it), and only without either by
  the configured steady-current criterion, which reads the noise of a measured voltage.
``auto`` (default) is ``sequence`` when the bag recorded the rig's own test sequence (its status
topic lists a ``pull`` phase), else ``commands`` when it has actuator commands, else
``sequence``. Replaying commands is open loop: where the recording's actuators were under
position control (lift, lower), a replayed force does not keep a model's pad on the recorded
path (the pad in the air is unstable under a given force), so the recording's own test
sequence is the faithful drive when there is one.
Without a supply command topic the measured supply voltage drives the circuit, through a
running median (:func:`measured_drive`) that keeps its steps but not its noise.

The simulated signals pass through the instruments' low-pass (``magbrake_sim.nodes.
instruments``) before the comparison, with the bandwidths of ``instruments`` (a ROS parameter
file with a ``rig_sensors`` section), else of the bag's ``custom_data: instruments``, else none.
"""
from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from magbrake_sim.errors import MagbrakeError
from magbrake_sim.outputs import jsonable

from ..errors import BagExistsError, ValidationError
from .metrics import (
    WINDOW_AFTER_S,
    WINDOW_BEFORE_S,
    channel_metrics,
    find_detachments,
    peak_in,
    pull_start_from_load_cell,
)
from .recording import Recording, load_recording

__all__ = ["validate", "compare", "base_metrics", "write_outputs", "channels_of", "drive_functions",
           "command_signal", "DRIVES"]

DRIVES = ("auto", "commands", "sequence")
INSTRUMENT_STEP_S = 1.0e-4  # [s] output interval of a run whose signals are low-passed
DRIVE_MEDIAN_S = 0.05  # [s] running median of a measured supply voltage that drives the run
VALIDATION_RTOL = 1.0e-6  # [1] integrator tolerance of the compared runs (see run_config)
# simulated column (without the pad prefix) -> instrument channel
_CHANNEL_OF_COLUMN = {"ammeter_current_A": "ammeter", "supply_voltage_V": "supply_voltage",
                      "load_cell_N": "load_cell", "gap_m": "displacement"}


def drive_functions(rec: Recording, drive: str) -> tuple[str, Callable[[float], float],
                                                          Callable[[float], np.ndarray] | None]:
    """(resolved drive, supply_voltage_V(t), actuator_force_N(t) or None for the sequence)."""
    if drive not in DRIVES:
        raise ValidationError(f"drive {drive!r}; allowed: {', '.join(DRIVES)}.")
    if drive == "auto":
        drive = ("sequence" if _ran_own_sequence(rec) or rec.actuator_t_s is None
                 else "commands")
    if drive == "commands" and rec.actuator_t_s is None:
        raise ValidationError(f"{rec.path}: drive 'commands' needs actuator commands; the bag "
                              "has none (use --drive sequence).")
    if rec.supply_command_t_s is not None and rec.supply_command_V is not None:
        tv, v = rec.supply_command_t_s, rec.supply_command_V
    else:
        ok = np.isfinite(rec.supply_voltage_V)
        if not ok.any():
            raise ValidationError(f"{rec.path}: neither supply commands nor a measured supply "
                                  "voltage: nothing to drive the circuit with.")
        tv, v = rec.t_s[ok], measured_drive(rec.t_s[ok], rec.supply_voltage_V[ok])

    voltage = command_signal(tv, v)
    if drive == "sequence":
        return drive, voltage, None
    ta, fa = rec.actuator_t_s, rec.actuator_force_N
    assert ta is not None and fa is not None
    last = len(ta) - 1

    def force(t: float) -> np.ndarray:
        k = int(np.searchsorted(ta, t, side="right"))  # fa[k-1] <= t < fa[k]
        if k <= 0:
            return fa[0].copy()
        if k > last:
            return fa[last].copy()
        w = (t - ta[k - 1]) / (ta[k] - ta[k - 1])
        return (1.0 - w) * fa[k - 1] + w * fa[k]

    return drive, voltage, force


def measured_drive(t_s: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A measured signal made fit to drive the simulation: a running median over
    ``DRIVE_MEDIAN_S``, which keeps steps and ramps of the supply but not the instrument's
    noise (a noisy voltage moves the emulated detachments and landings by tens of
    microseconds, far above the current's noise on its steep flanks)."""
    from scipy.ndimage import median_filter

    if len(t_s) < 3:
        return values
    dt = float(np.median(np.diff(t_s)))
    size = max(1, int(round(DRIVE_MEDIAN_S / dt))) | 1  # odd: centred
    return median_filter(values, size=size, mode="nearest")


def command_signal(t_s: np.ndarray, values: np.ndarray) -> Callable[[float], float]:
    """A scalar command stream as the simulation's input: linear between the commands, held
    before the first and after the last (how validation replays a recording's supply)."""
    t_s, values = np.asarray(t_s, float), np.asarray(values, float)

    def signal(t: float) -> float:
        return float(np.interp(t, t_s, values))

    return signal


def _ran_own_sequence(rec: Recording) -> bool:
    return any(phase == "pull" for _, phase in rec.sequence_phases or ())


def pull_start(rec: Recording, cfg, specs) -> tuple[float | None, str]:
    """(start [s] of the recording's first pull, where it came from); None: not known."""
    pulls = [t for t, phase in rec.sequence_phases or () if phase == "pull"]
    if pulls:
        return pulls[0], "sequence status topic"
    pad = _force_pad(rec)
    if pad is None:
        return None, "none (steady-current criterion)"
    detachments = find_detachments(rec.t_s, _first_gap(rec), rec.ammeter_current_A,
                                   gap_threshold_m=cfg.sequence.detachment_gap_m)
    first = detachments[0] if detachments else rec.duration_s
    bandwidth = {s.name: s.bandwidth_hz for s in specs}.get("load_cell", 0.0)
    lag = 1.0 / (2.0 * math.pi * bandwidth) if bandwidth > 0 else 0.0
    t = pull_start_from_load_cell(rec.t_s, rec.load_cell_N[:, pad], first,
                                  pull_start_N=cfg.sequence.pull_start_N,
                                  pull_rate_N_per_s=cfg.sequence.pull_rate_N_per_s, lag_s=lag)
    if t is None or t < 0:
        return None, "none (steady-current criterion)"
    return t, f"load cell ramp, pad {pad + 1}"


def run_config(cfg, *, pull_start_s: float | None = None,
               output_interval_s: float | None = None):
    """The configuration the models run with: the integrator's tolerance at most
    ``VALIDATION_RTOL`` (converged: at the configuration's default a landing's instant, and
    with it the current's dip, moves by a tenth of a millisecond, far above the noise), the
    sequence's contact phase ending at the recorded pull start, output rows every
    ``output_interval_s`` (fine enough for the instruments' low-pass)."""
    changes: dict[str, Any] = {"simulation.rtol": min(cfg.simulation.rtol, VALIDATION_RTOL)}
    if pull_start_s is not None:
        changes["sequence.contact_min_s"] = pull_start_s
        changes["sequence.contact_max_s"] = max(pull_start_s, 1e-9)
    if output_interval_s is not None:
        changes["simulation.output_interval_s"] = min(cfg.simulation.output_interval_s,
                                                      output_interval_s)
    return cfg.with_changes(**changes)


def instrument_response(series: dict[str, np.ndarray], specs) -> dict[str, np.ndarray]:
    """The simulated signals as the instruments see them (their low-pass, no noise)."""
    from magbrake_sim.nodes.instruments import low_pass

    bandwidth = {s.name: s.bandwidth_hz for s in specs}
    out = dict(series)
    for column, values in series.items():
        base = column.split("_", 1)[1] if column.startswith("pad") else column
        channel = _CHANNEL_OF_COLUMN.get(base)
        if channel and bandwidth.get(channel, 0.0) > 0:
            out[column] = low_pass(series["t_s"], values, bandwidth[channel])
    return out


def instrument_specs(rec: Recording, instruments: Path | None) -> tuple[list, str]:
    """(channel specs, their source): the parameter file, else the bag's description."""
    from magbrake_sim.nodes.instruments import InstrumentError, load_channel_specs, specs_from_json

    try:
        if instruments is not None:
            return load_channel_specs(instruments)[0], str(instruments)
        if "instruments" in rec.custom_data:
            return (specs_from_json(rec.custom_data["instruments"],
                                    where=f"{rec.path}: custom_data instruments"),
                    "bag metadata (custom_data instruments)")
    except InstrumentError as exc:
        raise ValidationError(str(exc)) from None
    return [], "none (ideal instruments)"


def channels_of(rec: Recording) -> list[tuple[str, str, np.ndarray, str]]:
    """(channel, unit, recorded values, simulated column) for every recorded channel."""
    out = [("ammeter_current", "A", rec.ammeter_current_A, "ammeter_current_A"),
           ("supply_voltage", "V", rec.supply_voltage_V, "supply_voltage_V")]
    for k in range(rec.pads):
        if np.isfinite(rec.load_cell_N[:, k]).any():
            out.append((f"load_cell_force_pad{k + 1}", "N", rec.load_cell_N[:, k],
                        f"pad{k + 1}_load_cell_N"))
    for k in range(rec.pads):
        if np.isfinite(rec.gap_m[:, k]).any():
            out.append((f"gap_pad{k + 1}", "m", rec.gap_m[:, k], f"pad{k + 1}_gap_m"))
    return [c for c in out if np.isfinite(c[2]).any()]


def _force_pad(rec: Recording) -> int | None:
    """Index of the first pad with a load cell (the paper measures pad 1's)."""
    for k in range(rec.pads):
        if np.isfinite(rec.load_cell_N[:, k]).any():
            return k
    return None


def _first_gap(rec: Recording) -> np.ndarray | None:
    for k in range(rec.pads):
        if np.isfinite(rec.gap_m[:, k]).any():
            return rec.gap_m[:, k]
    return None


def _peaks(t_s: np.ndarray, series: np.ndarray, t_det: float) -> dict[str, float] | None:
    p = peak_in(t_s, series, t_det - WINDOW_BEFORE_S, t_det + WINDOW_AFTER_S)
    return None if p is None else {"t_s": p.t_s, "value": p.value}


def _peak_errors(measured: dict | None, simulated: dict | None) -> dict[str, Any]:
    out: dict[str, Any] = {"measured": measured, "simulated": simulated}
    if measured and simulated:
        out["peak_error"] = simulated["value"] - measured["value"]
        out["peak_relative_error"] = (out["peak_error"] / abs(measured["value"])
                                      if measured["value"] else math.nan)
        out["peak_time_error_s"] = simulated["t_s"] - measured["t_s"]
    return out


def _simulate_model(rec: Recording, model: str, cfg, drive: str,
                    progress: bool, preroll_s: float = 0.0, specs=(),
                    ) -> tuple[dict[str, np.ndarray], dict[str, Any], float]:
    """Simulate the recording's span. ``preroll_s`` > 0 first settles the rig for that long
    under the recording's first commands (winding energised, current steady), for recordings
    that start in that state; the run then starts from the settled state at recording t = 0."""
    from magbrake_sim.simulate import simulate

    resolved, voltage, force = drive_functions(rec, drive)
    t = time.perf_counter()
    initial, shift_s = None, 0.0
    if preroll_s > 0:
        if force is None:
            raise ValidationError("--preroll needs the commands drive (the test sequence would "
                                  "start pulling during the settling run).")
        v0, f0 = voltage(0.0), force(0.0)

        def settling_force(tt: float) -> np.ndarray:
            # none while the current builds up (first half), then a ramp to the first command,
            # so that no pad is pulled off before its holding force exists
            return f0 * float(np.clip(2.0 * tt / preroll_s - 1.0, 0.0, 1.0))

        settled = simulate(cfg, model=model, pads=rec.pads, duration_s=preroll_s,
                           supply_voltage_V=lambda _t: v0, actuator_force_N=settling_force)
        initial, shift_s = settled.final_state, settled.final_state.t_s
    run_force = None if force is None else (lambda tt: force(tt - shift_s))
    result = simulate(cfg, model=model, pads=rec.pads, duration_s=rec.duration_s,
                      supply_voltage_V=lambda tt: voltage(tt - shift_s),
                      actuator_force_N=run_force, initial_state=initial, progress=progress)
    series = dict(result.timeseries)
    series["t_s"] = series["t_s"] - shift_s  # back on the recording's time base
    series = instrument_response(series, specs)
    return series, result.summary, time.perf_counter() - t


def compare(rec: Recording, sim: dict[str, np.ndarray], detachments: Sequence[float]) -> dict:
    """Metrics of one simulated time series against the recording."""
    t_sim = sim["t_s"]
    channels: dict[str, Any] = {}
    resampled: dict[str, np.ndarray] = {}
    for name, unit, measured, column in channels_of(rec):
        if column not in sim:
            raise ValidationError(f"the simulation has no column {column!r} for channel {name} "
                                  f"(it has: {', '.join(sorted(sim))}).")
        values = np.interp(rec.t_s, t_sim, sim[column], left=np.nan, right=np.nan)
        resampled[name] = values
        m = channel_metrics(measured, values)
        channels[name] = {"unit": unit, "rmse": m.rmse, "max_abs_error": m.max_abs_error,
                          "correlation": m.correlation, "samples": m.samples}
    pad = _force_pad(rec)
    per_det = []
    for j, t_det in enumerate(detachments):
        entry: dict[str, Any] = {"index": j + 1, "t_measured_s": t_det}
        window = (rec.t_s >= t_det - WINDOW_BEFORE_S) & (rec.t_s <= t_det + WINDOW_AFTER_S)
        pairs = [("current", rec.ammeter_current_A, resampled["ammeter_current"])]
        if pad is not None:
            pairs.append(("force", rec.load_cell_N[:, pad],
                          resampled[f"load_cell_force_pad{pad + 1}"]))
        for quantity, measured, simulated in pairs:
            entry[quantity] = _peak_errors(_peaks(rec.t_s, measured, t_det),
                                           _peaks(rec.t_s, simulated, t_det))
            # the paper's comparison: the error within the window only
            entry[quantity]["window_rmse"] = channel_metrics(measured[window],
                                                             simulated[window]).rmse
        per_det.append(entry)
    return {"channels": channels, "detachments": per_det, "resampled": resampled}


def validate(
    bag: Path | str,
    models: Sequence[str],
    out: Path | str,
    *,
    drive: str = "auto",
    config: Path | None = None,
    plots: bool = True,
    progress: bool = False,
    preroll_s: float = 0.0,
    instruments: Path | None = None,
) -> dict[str, Any]:
    """Run every model, write ``metrics.json``, ``report.md`` and plots into ``out`` (created;
    never overwritten). Returns the metrics. A model that fails is reported, not fatal.
    ``preroll_s``: see :func:`_simulate_model` (for recordings starting in steady state).
    ``instruments``: ROS parameter file whose ``rig_sensors`` section describes the
    recording's instruments (default: the bag's own description, if any)."""
    from magbrake_sim.config import load_config
    from magbrake_sim.em.registry import MODEL_NAMES

    out = Path(out)
    if out.exists():
        raise BagExistsError(f"{out} exists already, not overwriting.")
    if not models:
        raise ValidationError("no model given (e.g. --models literature,lumped).")
    if unknown := [m for m in models if m not in MODEL_NAMES]:
        raise ValidationError(f"unknown model {', '.join(unknown)}; available: "
                              f"{', '.join(MODEL_NAMES)}.")
    rec = load_recording(bag)
    resolved = drive_functions(rec, drive)[0]
    if resolved == "sequence":
        rec = rec.from_sequence_start()
    if preroll_s > 0 and resolved != "commands":
        raise ValidationError(f"--preroll needs the commands drive (--drive commands; the "
                              f"drive here is {resolved}: the test sequence would start "
                              "pulling during the settling run).")
    try:
        cfg = load_config(str(config) if config else None)
    except MagbrakeError as exc:
        raise ValidationError(str(exc)) from None
    specs, specs_source = instrument_specs(rec, instruments)
    gap_m = cfg.sequence.detachment_gap_m
    metrics, detachments = base_metrics(rec, source=str(Path(bag)), drive=resolved,
                                        detachment_gap_m=gap_m)
    metrics["preroll_s"] = preroll_s
    metrics["instruments"] = {"source": specs_source,
                              "bandwidth_hz": {s.name: s.bandwidth_hz for s in specs}}
    t_pull = None
    if resolved == "sequence":
        t_pull, where = pull_start(rec, cfg, specs)
        metrics["pull_start"] = {"t_s": t_pull, "source": where}
    low_passed = any(s.bandwidth_hz > 0 for s in specs)
    run_cfg = run_config(cfg, pull_start_s=t_pull,
                         output_interval_s=INSTRUMENT_STEP_S if low_passed else None)
    series: dict[str, dict[str, np.ndarray]] = {}
    for model in models:
        try:
            sim, summary, wall = _simulate_model(rec, model, run_cfg, resolved, progress,
                                                 preroll_s, specs)
            result = compare(rec, sim, detachments)
        except MagbrakeError as exc:
            metrics["models"][model] = {"status": "failed", "error": str(exc)}
            continue
        series[model] = result.pop("resampled")
        metrics["models"][model] = {
            "status": "ok", "wall_time_s": wall, "time_ratio": wall / rec.duration_s,
            "simulated_detachments_s": find_detachments(
                sim["t_s"], sim.get("pad1_gap_m"), sim["ammeter_current_A"],
                gap_threshold_m=gap_m),
            **result,
        }
    write_outputs(out, rec, metrics, series, detachments, plots=plots)
    return metrics


def base_metrics(rec: Recording, *, source: str, drive: str, detachment_gap_m: float,
                 ) -> tuple[dict[str, Any], list[float]]:
    """The part of metrics.json that describes the recording; and its detachment times [s]
    (gap above ``detachment_gap_m`` [m], the configuration's ``sequence.detachment_gap_m``)."""
    detachments = find_detachments(rec.t_s, _first_gap(rec), rec.ammeter_current_A,
                                   gap_threshold_m=detachment_gap_m)
    metrics: dict[str, Any] = {
        "bag": source,
        "synthetic": rec.custom_data.get("synthetic", "false") == "true",
        "custom_data": rec.custom_data,
        "drive": drive,
        "time_base": rec.time_base_text(),
        "detachment_gap_m": detachment_gap_m,
        "duration_s": rec.duration_s,
        "pads": rec.pads,
        "readings": int(len(rec.t_s)),
        "measured_detachments_s": detachments,
        "window_s": [-WINDOW_BEFORE_S, WINDOW_AFTER_S],
        "models": {},
    }
    return metrics, detachments


def write_outputs(out: Path, rec: Recording, metrics: dict[str, Any],
                  series: dict[str, dict[str, np.ndarray]], detachments: Sequence[float], *,
                  plots: bool = True) -> None:
    """metrics.json, report.md and plots, written into ``out.partial`` and renamed."""
    out = Path(out)
    partial = out.with_name(out.name + ".partial")
    for existing in (out, partial):
        if existing.exists():
            raise BagExistsError(f"{existing} exists already, not overwriting.")
    partial.mkdir(parents=True)
    try:
        from .report import write_plots, write_report

        images = write_plots(partial, rec, series, detachments) if plots else []
        (partial / "metrics.json").write_text(json.dumps(jsonable(metrics), indent=2) + "\n")
        write_report(partial / "report.md", metrics, images)
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
