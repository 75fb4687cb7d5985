"""``magbrake simulate``: the in-process rig on a configuration, one model or several."""
from __future__ import annotations

import argparse
from pathlib import Path

from .em.registry import model_names


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="run the detachment test in process (no ROS)",
        description="Run the rig's detachment test in process and write timeseries.csv, "
                    "summary.json and plot.png into --out. All quantities SI.")
    p.add_argument("--config", type=Path, default=None,
                   help="rig configuration YAML (default: config/default.yaml)")
    p.add_argument("--model", default=None,
                   help=f"electromagnetic model: {', '.join(model_names())} (default: the "
                        f"configuration's)")
    p.add_argument("--compare", default=None, metavar="M1,M2,...",
                   help="run several models and overlay them in one plot (compare.png); "
                        "each model's outputs go to OUT/<model>/")
    p.add_argument("--pads", type=int, default=None, help="number of pads (default: config's)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated time [s] (default: until the test sequence ends)")
    p.add_argument("--method", choices=["auto", "compiled", "stiff", "fixed"], default=None,
                   help="auto: compiled where it applies, else stiff (summary.json's "
                        "method_fallback says why); compiled: numba Rosenbrock-W for lumped, "
                        "table, magnetic_circuit and flux_map with parallel pads (no mutual "
                        "inductance), faster than stiff by the ratios of "
                        "benchmarks/results_core.md; stiff: scipy Radau, any model and circuit; "
                        "fixed: the ROS graph's fixed-step scheme, step simulation.fixed_step_s "
                        "[s] (default: simulation.method, auto in config/default.yaml)")
    p.add_argument("--out", type=Path, default=Path("out/simulate"),
                   help="output folder (default: out/simulate)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def _print_summary(summary: dict) -> None:
    det = ", ".join(f"{d['load_cell_N'] / 1e3:.3f} kN at {d['t_s']:.4f} s"
                    for d in summary["detachments"]) or "none"
    print(f"model {summary['model']}, {summary['pads']} pads ({summary['topology']}), "
          f"method {summary['method']}")
    if summary.get("method_fallback"):
        print(f"  (auto: {summary['method_fallback']})")
    print(f"  steady current   {summary['steady_current_A']:.4g} A "
          f"(V / (R_s + R_amm + R/n) = {summary['steady_current_expected_A']:.4g} A)"
          if summary["steady_current_A"] is not None else "  steady current   not reached")
    print(f"  peak current     {summary['peak_current_A']:.4g} A at "
          f"{summary['t_peak_current_s']:.4f} s")
    print(f"  detachments      {det}")
    print(f"  peak load cell   {summary['peak_load_cell_N'] / 1e3:.3f} kN")
    print(f"  simulated {summary['sim_time_s']:.3f} s in {summary['wall_time_s']:.2f} s "
          f"(time ratio {summary['time_ratio']:.3g})")


def run(args: argparse.Namespace) -> int:
    from .config import load_config  # the physics only once a run starts (fast --help)
    from .outputs import plot_runs, write_json
    from .simulate import simulate

    cfg = load_config(args.config)
    models = [m.strip() for m in args.compare.split(",")] if args.compare else [args.model]
    results = []
    for name in models:
        result = simulate(cfg, model=name, pads=args.pads, duration_s=args.duration,
                          method=args.method, progress=not args.quiet)
        out = args.out / result.summary["model"] if args.compare else args.out
        paths = result.write(out)
        _print_summary(result.summary)
        print(f"  wrote {', '.join(paths.values())}")
        results.append(result)
    if args.compare:
        plot_runs(args.out / "compare.png", results,
                  title=f"magbrake: model comparison, {results[0].summary['pads']} pads")
        write_json(args.out / "compare.json", {r.summary["model"]: r.summary for r in results})
        print(f"  wrote {args.out / 'compare.png'}")
    return 0
