"""Time ratio (wall / simulated) of the in-process simulator on the paper's 0.35 s analysis
window around a detachment, per EM model and integrator, and its growth with pad count.

    .venv/bin/python benchmarks/bench_core.py [--pads 1,10,100] [--repeat 3] [--markdown FILE]
        [--methods stiff,compiled,fixed] [--models lumped,table,magnetic_circuit]
        [--baseline-src DIR] [--rounds N]

``--baseline-src DIR`` (DIR/src/magbrake_sim and DIR/config, e.g. from ``git archive REV
src/magbrake_sim config | tar -x -C DIR``) also runs every case on that older source tree,
imported as the package ``magbrake_baseline``, alternating with the current one in this
process (method names get a ``@baseline`` suffix): speed-ups are measured side by side, not
across runs. ``--rounds N`` times the whole table N times in the same process and summarises
each case's wall time over its baseline's per round (min / median / max).

Each case: the rig is first settled in contact at steady current (not timed), then the timed
run starts a force ramp that detaches every pad about 0.1 s into the 0.35 s window (ramp from
80 % of the pad's breakaway force plus weight, 20 % more in 0.1 s). Every configuration runs in
the same process, side by side (the methods' repeats alternate); the figure is the best of
--repeat runs (the machine is shared and noisy). Compilation (numba) is warmed up before
timing. The wall time is that of the whole simulate() call (rig set-up, integration, outputs,
summary). Methods: ``stiff`` (scipy Radau, the default), ``compiled`` (numba Rosenbrock-W,
models with a compiled kernel only) and ``fixed`` (the nodes' partitioned step, 10 pads at
most); ``compiled_exact`` is ``compiled`` with every output row evaluated exactly
(``compiled.EXACT_ROWS``, the behaviour before the rows' loads were interpolated), to compare
the two side by side; ``compiled_every_pad`` is ``compiled`` integrating every pad
(``simulation.group_identical_pads: false``): the window's pads are identical, so ``compiled``
integrates them as one group (see compiled.groups.PadGroups), and this is the cost of as many
distinct pads. The scaling exponent is the slope of log(wall) against log(pads) between
consecutive pad counts.
"""
from __future__ import annotations

import argparse
import importlib
import platform
import time
from itertools import pairwise
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

import magbrake_sim
from baseline import import_baseline
from magbrake_sim.errors import ModelError

WINDOW_S = 0.35
MODELS = ["literature", "lumped", "table", "magnetic_circuit", "flux_map"]


def package(pkg=magbrake_sim) -> SimpleNamespace:
    """What a case needs from a magbrake_sim package (the current one or a baseline)."""
    name = pkg.__name__
    return SimpleNamespace(
        load_config=pkg.load_config, simulate=pkg.simulate,
        compiled=importlib.import_module(f"{name}.compiled"),
        create_model=importlib.import_module(f"{name}.em").create_model)


def load_baseline(src_dir: str) -> SimpleNamespace:
    """An older source tree's package, imported as ``magbrake_baseline`` beside the current."""
    return package(import_baseline(src_dir))


def window_case(model: str, pads: int, method: str, pkg: SimpleNamespace | None = None,
                settle_model: str | None = None, changes: dict | None = None):
    """A timed run of the window (a closure returning (wall, result, CPU time)). The rig is
    settled with ``settle_model`` (default: ``model``; bench_fem settles the complete model's
    runs with flux_map, its tables) and ``changes`` are extra configuration changes of the
    timed run (e.g. ``simulation.fixed_step_s``)."""
    pkg = pkg or package()
    load_config, simulate, create_model, compiled = (pkg.load_config, pkg.simulate,
                                                     pkg.create_model, pkg.compiled)
    exact_rows = method == "compiled_exact"
    every_pad = method == "compiled_every_pad"
    method = "compiled" if exact_rows or every_pad else method
    settle_model = settle_model or model
    cfg = load_config(None).with_changes(**{
        "pads.count": pads, "electromagnetic.model": settle_model,
        "pads.defaults.thermal.enabled": False})
    settled = simulate(cfg.with_changes(**{"sequence.enabled": False}), duration_s=0.4)
    state = settled.final_state
    current = settled.timeseries["pad1_current_A"][-1]
    # The breakaway force: the largest pull over the gap (at contact for the magnetic
    # circuit; near 0.1 mm for the table, whose L'(y) is steepest there), plus the weight.
    em = create_model(settle_model, cfg.with_changes(**{"pads.count": 1}))
    poses = np.zeros((1, 6))
    pull = []
    for gap in np.linspace(0.0, 1e-3, 101):
        poses[0, 1] = gap
        pull.append(-em.evaluate([current], poses).force_N[0, 1])
    hold = max(pull) + 30.0 * 9.81
    run_cfg = cfg.with_changes(**{
        "sequence.detachments": 1, "sequence.contact_min_s": 0.0,
        "sequence.pull_start_N": 0.8 * hold, "sequence.pull_rate_N_per_s": 0.2 * hold / 0.1,
        "sequence.lift_time_s": 1.0, "simulation.method": method,
        "electromagnetic.model": model, **(changes or {})})
    if every_pad and "group_identical_pads" in type(run_cfg.simulation).model_fields:
        # Older trees (a baseline) integrate every pad anyway.
        run_cfg = run_cfg.with_changes(**{"simulation.group_identical_pads": False})

    def run():
        compiled.EXACT_ROWS = exact_rows
        try:
            start, cpu_start = time.perf_counter(), time.process_time()
            result = simulate(run_cfg, duration_s=WINDOW_S, initial_state=state)
            return (time.perf_counter() - start, result, time.process_time() - cpu_start)
        finally:
            compiled.EXACT_ROWS = False
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pads", default="1,10,100")
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--methods", default="stiff,compiled,fixed")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=1,
                        help="time the whole table this many times (after one warm-up); with "
                             "--baseline-src, each case's wall time over the baseline's, per "
                             "round, is summarised at the end")
    parser.add_argument("--markdown", type=Path, default=None, help="append a results table")
    parser.add_argument("--baseline-src", default=None,
                        help="also run every case on this older source tree (see above)")
    args = parser.parse_args()
    packages = {"": package()}
    if args.baseline_src:
        packages["@baseline"] = load_baseline(args.baseline_src)
    pads_list = [int(p) for p in args.pads.split(",")]
    groups = []  # (model, pads, {method: timed run}), warmed up
    for model in args.models.split(","):
        for pads in pads_list:
            cases = {}
            for method in args.methods.split(","):
                for suffix, pkg in packages.items():
                    if method.startswith("compiled"):
                        try:
                            pkg.compiled.compiled_em(pkg.create_model(
                                model, pkg.load_config(None).with_changes(**{"pads.count": 1})))
                        except (ModelError, pkg.compiled.ModelError):
                            continue  # no compiled kernel for this model
                    if method == "fixed" and pads > 10:
                        continue  # the fixed-step scheme is the nodes' tick, not a batch tool
                    cases[method + suffix] = window_case(model, pads, method, pkg)
                    cases[method + suffix]()  # warm-up (compilation, caches)
            groups.append((model, pads, cases))
    rounds = []  # per round: (model, method, pads, best, ratio, steps, detached, cpu, rhs)
    for number in range(args.rounds):
        print(("" if number == 0 else "\n") + (f"round {number + 1} of {args.rounds}, "
              if args.rounds > 1 else "") + time.strftime("%H:%M:%S UTC", time.gmtime()))
        print(f"{'model':18s} {'method':18s} {'pads':>5s} {'wall_s':>9s} {'ratio':>9s} "
              f"{'cpu_ratio':>9s} {'steps':>7s} {'rhs':>7s} {'detached':>9s}")
        rows = []
        for model, pads, cases in groups:
            # The methods' repeats alternate (fairer on a shared machine than one after another).
            timed: dict[str, list[Any]] = {method: [] for method in cases}
            for _ in range(args.repeat):
                for method, run in cases.items():
                    timed[method].append(run())
            for method in cases:
                best, result, _ = min(timed[method], key=lambda r: r[0])
                cpu = min(r[2] for r in timed[method])
                ratio = best / WINDOW_S
                steps = result.summary["integrator"]["steps"]
                detached = len(result.summary["pad_detachments"])
                rhs = result.summary["integrator"].get("rhs_evaluations", 0)
                rows.append((model, method, pads, best, ratio, steps, detached, cpu, rhs))
                print(f"{model:18s} {method:18s} {pads:5d} {best:9.4f} {ratio:9.4f} "
                      f"{cpu / WINDOW_S:9.4f} {steps:7d} {rhs:7d} {detached:9d}", flush=True)
        rounds.append(rows)
    # Over several rounds, each case's best round.
    best_rows = [min(case, key=lambda row: row[3]) for case in zip(*rounds, strict=True)]
    exponents = _scaling(best_rows)
    for (model, method), slopes in exponents.items():
        print(f"scaling {model} {method}: " + ", ".join(
            f"{a}->{b} pads: {e:.2f}" for a, b, e in slopes))
    paired = _paired_ratios(rounds) if args.baseline_src else {}
    for (model, method, pads), ratios in paired.items():
        print(f"{model} {method} {pads} pads: wall / baseline " + _spread(ratios))
    if args.markdown:
        with args.markdown.open("a") as f:
            f.write(f"\n### {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
                    f"{platform.processor() or platform.machine()}, numpy {np.__version__}"
                    + (f", best of {args.rounds} rounds" if args.rounds > 1 else "") + "\n\n")
            f.write("| model | integrator | pads | wall [s] | time ratio | CPU-time ratio | steps "
                    "| RHS evaluations | pads detached |\n")
            f.write("|---|---|---:|---:|---:|---:|---:|---:|---:|\n")
            for model, method, pads, best, ratio, steps, detached, cpu, rhs in best_rows:
                f.write(f"| {model} | {method} | {pads} | {best:.4f} | {ratio:.4f} | "
                        f"{cpu / WINDOW_S:.4f} | {steps} | {rhs} | {detached} |\n")
            f.write("\nScaling exponent (d log wall / d log pads):\n\n")
            for (model, method), slopes in exponents.items():
                f.write(f"- {model}, {method}: " + ", ".join(
                    f"{a}→{b} pads {e:.2f}" for a, b, e in slopes) + "\n")
            if paired:
                f.write(f"\nWall time over the baseline's, per round ({args.rounds} rounds, "
                        "min / median / max):\n\n")
                for (model, method, pads), ratios in paired.items():
                    f.write(f"- {model}, {method}, {pads} pads: {_spread(ratios)}\n")


def _paired_ratios(rounds) -> dict[tuple[str, str, int], list[float]]:
    """Each case's wall time over its baseline's (method@baseline) in the same round."""
    out: dict[tuple[str, str, int], list[float]] = {}
    for rows in rounds:
        walls = {(model, method, pads): best for model, method, pads, best, *_ in rows}
        for (model, method, pads), best in walls.items():
            base = walls.get((model, method + "@baseline", pads))
            if base:
                out.setdefault((model, method, pads), []).append(best / base)
    return out


def _spread(values: list[float]) -> str:
    return (f"{min(values):.3f} / {float(np.median(values)):.3f} / {max(values):.3f}"
            if len(values) > 1 else f"{values[0]:.3f}")


def _scaling(rows) -> dict[tuple[str, str], list[tuple[int, int, float]]]:
    """Slope of log(wall) against log(pads) between consecutive pad counts."""
    by_case: dict[tuple[str, str], list[tuple[int, float]]] = {}
    for model, method, pads, best, *_ in rows:
        by_case.setdefault((model, method), []).append((pads, best))
    out = {}
    for key, points in by_case.items():
        points.sort()
        out[key] = [(a, b, float(np.log(wb / wa) / np.log(b / a)))
                    for (a, wa), (b, wb) in pairwise(points)]
    return {k: v for k, v in out.items() if v}


if __name__ == "__main__":
    main()
