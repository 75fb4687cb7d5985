"""``magbrake bag {record,play,info,import-csv,recover}`` and ``magbrake validate``.

Registered by ``magbrake_sim.cli`` through :func:`register`. rclpy is imported only by the
subcommands that start a node, so ``info``, ``import-csv`` and ``validate`` work without ROS.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from .errors import CsvImportError

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    bag = subparsers.add_parser("bag", help="record, replay, inspect and import rig bags")
    bag_sub = bag.add_subparsers(dest="bag_command", metavar="BAG_COMMAND")
    bag.set_defaults(func=lambda args: (bag.print_help(), 2)[1])

    p = bag_sub.add_parser("info", help="topics, types, counts, duration and rates of a bag")
    p.add_argument("bag", type=Path, help="rosbag2 folder (MCAP or sqlite3 storage)")
    p.set_defaults(func=_info)

    p = bag_sub.add_parser("recover", help="rebuild a bag from a killed recording or bare MCAP")
    p.add_argument("source", type=Path, help="<bag>.partial folder, bag folder or .mcap file")
    p.add_argument("--out", type=Path, default=None, help="new bag (default: name without .partial)")
    p.set_defaults(func=_recover)

    p = bag_sub.add_parser("import-csv", help="convert a rig acquisition CSV into a bag")
    p.add_argument("csv", type=Path)
    p.add_argument("--out", type=Path, required=True, help="bag folder to create (never overwritten)")
    p.add_argument("--mapping", type=Path, help="mapping YAML (see rig_bridge.csv_import)")
    p.add_argument("--time-column", help="time column (default: time)")
    p.add_argument("--time-unit", choices=["s", "ms"])
    p.add_argument("--time-base", choices=["relative", "absolute"])
    p.add_argument("--start-ns", type=int, help="bag time [ns] of relative time 0")
    p.add_argument("--pads", type=int, help="number of pads (default 10)")
    p.add_argument(
        "--column", action="append", default=[], metavar="FIELD=COL[,COL...][:UNIT]",
        help="map a field (ammeter_current_a, supply_voltage_v, load_cell_force_n, "
             "displacement_m, supply_command_v, actuator_force_n) to columns; repeatable")
    p.set_defaults(func=_import_csv)

    p = bag_sub.add_parser("synth", help="synthesise a labelled reference recording from a model")
    p.add_argument("--out", type=Path, required=True, help="bag folder to create")
    p.add_argument("--model", default="magnetic_circuit",
                   help="electromagnetic model (default: magnetic_circuit, the shipped reference "
                        "bag's; flux_map is the default configuration's, fem the complete model)")
    p.add_argument("--rate", type=float, default=1000.0, help="acquisition rate [Hz]")
    p.add_argument("--seed", type=int, default=1, help="noise seed")
    p.add_argument("--config", type=Path, default=None, help="rig configuration YAML")
    p.set_defaults(func=_synth)

    from . import record_cli, play_cli  # argument definitions only; no rclpy at import

    record_cli.register(bag_sub)
    play_cli.register(bag_sub)

    from . import validate_cli

    validate_cli.register(subparsers)


def _info(args: argparse.Namespace) -> int:
    from .info import bag_info, format_info

    print(format_info(bag_info(args.bag)))
    return 0


def _recover(args: argparse.Namespace) -> int:
    from .recover import recover

    r = recover(args.source, args.out)
    state = "complete" if r.complete else f"truncated after byte {r.bytes_read} of {r.bytes_total}"
    print(f"recovered {r.messages} messages from {r.source} ({state}) into {r.destination}")
    return 0


def _synth(args: argparse.Namespace) -> int:
    from .synth import synthesise

    command = (f"magbrake bag synth --out {args.out} --model {args.model} --rate {args.rate:g} "
               f"--seed {args.seed}" + (f" --config {args.config}" if args.config else ""))
    meta = synthesise(args.out, model=args.model, rate_hz=args.rate, seed=args.seed,
                      config=args.config, command=command)
    print(f"wrote {args.out}: model {meta['model']}, detachments at {meta['detachments_s']} s, "
          f"peak current {meta['peak_current_A']:.2f} A")
    return 0


def _import_csv(args: argparse.Namespace) -> int:
    from .csv_import import ColumnMap, CsvMapping, import_csv, load_mapping

    mapping = load_mapping(args.mapping) if args.mapping else CsvMapping()
    for name in ("time_column", "time_unit", "time_base", "start_ns", "pads"):
        if getattr(args, name) is not None:
            setattr(mapping, name, getattr(args, name))
    for item in args.column:
        field, sep, rest = item.partition("=")
        if not sep or not rest:
            raise CsvImportError(f"{args.csv}: --column {item!r}: expected FIELD=COL[:UNIT].")
        cols, _, unit = rest.partition(":")
        from .csv_import import _si_unit

        mapping.fields[field] = ColumnMap([c for c in cols.split(",") if c], unit or _si_unit(field))
    counts = import_csv(args.csv, args.out, mapping)
    total = sum(counts.values())
    print(f"wrote {total} messages to {args.out}: " + ", ".join(f"{k}={v}" for k, v in counts.items()))
    return 0
