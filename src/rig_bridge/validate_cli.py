"""``magbrake validate --bag DIR --models literature,lumped,... --out DIR``."""
from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "validate", help="compare the models with a recording (metrics.json, report, plots)")
    p.add_argument("--bag", type=Path, help="recording (rosbag2 folder)")
    p.add_argument("--models",
                   help="comma-separated electromagnetic models, e.g. literature,lumped")
    p.add_argument("--out", type=Path, required=True, help="output folder (never overwritten)")
    p.add_argument("--drive", choices=["auto", "commands", "sequence"], default="auto",
                   help="what drives the simulation: the configured test sequence, started "
                        "when the recording's pull starts (default when the bag recorded the "
                        "rig's test sequence or has no actuator commands), or the recorded "
                        "commands, replayed open loop")
    p.add_argument("--instruments", type=Path, default=None, metavar="PARAMS_YAML",
                   help="ROS parameter file whose rig_sensors section describes the "
                        "recording's instruments (e.g. config/rig.params.yaml): the simulated "
                        "signals pass through their low-pass (default: the bag's own "
                        "description in its metadata, else none)")
    p.add_argument("--config", type=Path, default=None, help="rig configuration YAML")
    p.add_argument("--preroll", type=float, default=0.0, metavar="S",
                   help="settle S seconds under the first commands before t = 0 (for "
                        "recordings that start energised, in steady state; commands drive)")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--progress", action="store_true", help="simulation progress on stderr")
    live = p.add_argument_group("live comparison (rig_bridge.live_compare), instead of --bag")
    live.add_argument("--live", action="store_true",
                      help="compare the player's replayed readings with the running rig graph's")
    live.add_argument("--measured-topic", default="/magbrake/recorded/readings")
    live.add_argument("--simulated-topic", default="/magbrake/instruments/readings")
    live.add_argument("--label", default="rig_graph", help="name of the compared model")
    live.add_argument("--offset", type=float, default=0.0, help="simulated time shift [s]")
    live.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.set_defaults(func=_validate)


def _validate(args: argparse.Namespace) -> int:
    from .errors import ValidationError

    if args.live:
        from .live_compare import run

        return run(args)
    if args.bag is None or not args.models:
        raise ValidationError("validate needs --bag and --models (or --live).")
    from .validation import validate

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    metrics = validate(args.bag, models, args.out, drive=args.drive, config=args.config,
                       plots=not args.no_plots, progress=args.progress,
                       preroll_s=args.preroll, instruments=args.instruments)
    failed = [m for m, r in metrics["models"].items() if r["status"] != "ok"]
    for model, result in metrics["models"].items():
        if result["status"] != "ok":
            print(f"{model}: FAILED: {result['error']}")
            continue
        cur = result["channels"]["ammeter_current"]
        print(f"{model}: ammeter current RMSE {cur['rmse']:.4g} A, max error "
              f"{cur['max_abs_error']:.4g} A, correlation {cur['correlation']:.3f} "
              f"({result['wall_time_s']:.1f} s)")
    print(f"wrote {args.out}/metrics.json, report.md")
    return 1 if failed else 0
