"""The validation report: Markdown with the metric tables, and plots overlaying the
measurement and each model, around each detachment (as the paper's Figs 16-17) and over the
whole recording. matplotlib is imported here only (Agg backend, no display)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .metrics import WINDOW_AFTER_S, WINDOW_BEFORE_S
from .recording import Recording

__all__ = ["write_plots", "write_report"]


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _force_pad(rec: Recording) -> int | None:
    finite = [k for k in range(rec.pads) if np.isfinite(rec.load_cell_N[:, k]).any()]
    return finite[0] if finite else None


def _panel(ax, t, measured, series, key, label, window=None) -> None:
    sel = slice(None) if window is None else (t >= window[0]) & (t <= window[1])
    # drawn wide underneath, so that a model on top of it leaves it visible
    ax.plot(t[sel], measured[sel], color="0.55", lw=3.0, label="measurement")
    for model, values in series.items():
        if key in values:
            ax.plot(t[sel], values[key][sel], lw=1.0, label=model)
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)
    if key.startswith("gap"):  # a model whose pad flies off must not flatten the measurement
        shown = measured[sel][np.isfinite(measured[sel])]
        if shown.size:
            lo, hi = float(shown.min()), float(shown.max())
            margin = 0.25 * (hi - lo) + 1e-3 * max(abs(lo), abs(hi), 1.0)
            ax.set_ylim(lo - margin, hi + margin)


def write_plots(out: Path, rec: Recording, series: dict[str, dict[str, np.ndarray]],
                detachments: Sequence[float]) -> list[str]:
    """PNG files (names relative to ``out``): overview, then one per detachment."""
    plt = _pyplot()
    pad = _force_pad(rec)
    gap = next((k for k in range(rec.pads) if np.isfinite(rec.gap_m[:, k]).any()), None)
    rows = [("ammeter_current", rec.ammeter_current_A, "ammeter current [A]")]
    if pad is not None:
        rows.append((f"load_cell_force_pad{pad + 1}", rec.load_cell_N[:, pad],
                     f"load cell, pad {pad + 1} [N]"))
    if gap is not None:
        rows.append((f"gap_pad{gap + 1}", rec.gap_m[:, gap] * 1e3, f"gap, pad {gap + 1} [mm]"))
    names: list[str] = []
    windows = [None] + [(t - WINDOW_BEFORE_S, t + WINDOW_AFTER_S) for t in detachments]
    for j, window in enumerate(windows):
        fig, axes = plt.subplots(len(rows), 1, sharex=True, figsize=(8, 2.4 * len(rows)))
        axes = np.atleast_1d(axes)
        for ax, (key, measured, label) in zip(axes, rows, strict=True):
            scaled = {m: ({key: v[key] * 1e3} if key.startswith("gap") else v)
                      for m, v in series.items()}
            _panel(ax, rec.t_s, measured, scaled, key, label, window)
        axes[-1].set_xlabel("time [s]")
        axes[0].legend(loc="best", fontsize=8)
        title = ("whole recording" if window is None
                 else f"detachment {j} (t = {detachments[j - 1]:.3f} s)")
        axes[0].set_title(f"{rec.path.name}: {title}")
        fig.tight_layout()
        name = "overview.png" if window is None else f"detachment_{j}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)
    return names


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def write_report(path: Path, metrics: dict[str, Any], images: Sequence[str]) -> None:
    lines = [f"# Validation of the models against `{metrics['bag']}`", ""]
    if metrics["synthetic"]:
        lines += ["> **Synthetic recording**: produced by the simulator itself (see the bag's "
                  "README), not a test-centre measurement.", ""]
    lines += [f"- drive: **{metrics['drive']}** (see `rig_bridge.validation.run`)",
              f"- time base: **{metrics['time_base']}**",
              f"- duration {metrics['duration_s']:.3f} s, {metrics['readings']} readings, "
              f"{metrics['pads']} pads",
              "- detachments found in the recording at: "
              + (", ".join(f"{t:.4f} s" for t in metrics["measured_detachments_s"]) or "none"),
              f"- analysis window around a detachment: {metrics['window_s'][0]} s to "
              f"+{metrics['window_s'][1]} s",
              f"- detachment: gap above {metrics['detachment_gap_m']:g} m"]
    if "instruments" in metrics:
        bw = ", ".join(f"{k} {v:g} Hz" for k, v in metrics["instruments"]["bandwidth_hz"].items())
        lines.append(f"- instruments' low-pass applied to the simulation: {bw or 'none'} "
                     f"(from {metrics['instruments']['source']})")
    if pull := metrics.get("pull_start"):
        when = "-" if pull["t_s"] is None else f"{pull['t_s']:.4f} s"
        lines.append(f"- the sequence's first pull starts at {when} (from {pull['source']})")
    lines.append("")
    if metrics["drive"] == "commands":
        lines += ["In `commands` mode the simulated load cell reads the replayed actuator "
                  "command, so load-cell errors compare command and measurement; the models "
                  "differ in current, gap and detachment timing. The replay is open loop: "
                  "after a detachment under position control a replayed force does not keep "
                  "a model's pad on the recorded path.", ""]
    elif metrics["drive"] == "sequence":
        lines += ["In `sequence` mode each model runs the rig's test sequence (force ramp "
                  "until its pad detaches, then position control), so load-cell errors show "
                  "each model's own detachment force and timing.", ""]
    lines += ["## Per channel", "", "| model | channel | unit | RMSE | max error | correlation |",
              "|---|---|---|---|---|---|"]
    for model, m in metrics["models"].items():
        if m["status"] != "ok":
            lines.append(f"| {model} | **failed**: {m['error']} | | | | |")
            continue
        for ch, c in m["channels"].items():
            lines.append(f"| {model} | {ch} | {c['unit']} | {_fmt(c['rmse'])} | "
                         f"{_fmt(c['max_abs_error'])} | {_fmt(c['correlation'], 3)} |")
    lines += ["", "## Per detachment (peaks in the window)", "",
              "| model | # | quantity | measured peak | simulated peak | error | time error [s] "
              "| window RMSE |",
              "|---|---|---|---|---|---|---|---|"]
    for model, m in metrics["models"].items():
        if m["status"] != "ok":
            continue
        for d in m["detachments"]:
            for q in ("current", "force"):
                if q not in d:
                    continue
                e = d[q]
                meas = e["measured"]["value"] if e["measured"] else None
                sim = e["simulated"]["value"] if e["simulated"] else None
                lines.append(f"| {model} | {d['index']} | {q} | {_fmt(meas)} | {_fmt(sim)} | "
                             f"{_fmt(e.get('peak_error'))} | {_fmt(e.get('peak_time_error_s'), 3)} "
                             f"| {_fmt(e.get('window_rmse'))} |")
    lines += ["", "## Run time", "", "| model | wall time [s] | wall / simulated time |",
              "|---|---|---|"]
    for model, m in metrics["models"].items():
        if m["status"] == "ok" and "wall_time_s" in m:
            lines.append(f"| {model} | {m['wall_time_s']:.2f} | {m['time_ratio']:.2f} |")
    if images:
        lines += ["", "## Plots", ""] + [f"![{name}]({name})" for name in images]
    path.write_text("\n".join(lines) + "\n")
