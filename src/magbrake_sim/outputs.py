"""Writing a run's results: timeseries.csv, summary.json, plot.png (and comparison plots)."""
from __future__ import annotations

import json
import os
import secrets
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple, Sequence

import numpy as np

if TYPE_CHECKING:
    from .simulate import SimulationResult

__all__ = ["write_outputs", "write_csv", "write_json", "jsonable", "plot_runs", "RunData"]


class RunData(NamedTuple):
    """A run's columns and summary, what the writers read (the ROS graph's recorder has them
    without a SimulationResult)."""

    timeseries: dict[str, np.ndarray]
    summary: dict[str, Any]


def _atomic_write(path: Path, write, binary: bool = False) -> None:
    """Write through a temporary file in the same folder, then rename: never a torn file.
    The file gets the user's usual permissions (0666 less the umask), like ``open``'s."""
    path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
        try:
            fd = os.open(tmp, flags, 0o666)
            break
        except FileExistsError:
            continue
    try:
        with (os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="")) as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    names = list(columns)
    data = np.column_stack([columns[c] for c in names]) if names else np.zeros((0, 0))

    def write(handle):
        handle.write(",".join(names) + "\n")
        np.savetxt(handle, data, delimiter=",", fmt="%.9g")
    _atomic_write(path, write)


def jsonable(value: Any) -> Any:
    """``value`` as strict JSON takes it: numpy arrays as lists, numpy scalars as Python
    numbers, NaN and infinities as null."""
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def write_json(path: Path, data: dict) -> None:
    def dump(h: IO[str]) -> None:
        json.dump(jsonable(data), h, indent=2)
        h.write("\n")

    _atomic_write(path, dump)


def plot_runs(path: Path, runs: Sequence["SimulationResult | RunData"], title: str = "") -> None:
    """Ammeter current, load-cell force and gap (pad 1) against time, one line per run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for run in runs:
        ts = run.timeseries
        label = run.summary["model"]
        axes[0].plot(ts["t_s"], ts["ammeter_current_A"], label=label, lw=1.2)
        axes[1].plot(ts["t_s"], ts["load_cell_N"] / 1e3, label=label, lw=1.2)
        axes[2].plot(ts["t_s"], ts["gap_m"] * 1e3, label=label, lw=1.2)
        for d in run.summary["detachments"]:
            axes[1].plot(d["t_s"], d["load_cell_N"] / 1e3, "o", ms=4, color="k")
    axes[0].set_ylabel("ammeter current [A]")
    axes[1].set_ylabel("load cell, pad 1 [kN]")
    axes[2].set_ylabel("gap, pad 1 [mm]")
    axes[2].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    first = runs[0].summary
    fig.suptitle(title or f"magbrake: {first['pads']} pads, detachment test")
    fig.tight_layout()
    try:
        _atomic_write(path, lambda handle: fig.savefig(handle, format="png", dpi=110),
                      binary=True)
    finally:
        plt.close(fig)


def write_outputs(result: "SimulationResult | RunData", out_dir, *,
                  plot: bool = True) -> dict[str, str]:
    out = Path(out_dir)
    paths = {"timeseries": out / "timeseries.csv", "summary": out / "summary.json"}
    write_csv(paths["timeseries"], result.timeseries)
    write_json(paths["summary"], result.summary)
    if plot:
        paths["plot"] = out / "plot.png"
        plot_runs(paths["plot"], [result])
    return {k: str(v) for k, v in paths.items()}
