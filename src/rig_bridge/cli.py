"""``magbrake bag {record,play,info,import,recover}`` and ``magbrake validate``.

Registered by ``magbrake_sim.cli`` through :func:`register`. rclpy is imported only by the
subcommands that start a node, so ``info``, ``import`` and ``validate`` work without ROS.
"""
from __future__ import annotations

import argparse
from pathlib import Path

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
    p.add_argument("--out", type=Path, default=None,
                   help="new bag (default: name without .partial)")
    p.set_defaults(func=_recover)

    p = bag_sub.add_parser(
        "import", aliases=["import-csv"],
        help="convert an acquisition file (CSV, MATLAB .mat, NI TDMS) into a bag",
        description="Convert a test centre's acquisition export into a bag on the rig's topics. "
                    "The format follows the suffix (.csv/.txt/.tsv, .mat, .tdms; else the file's "
                    "first bytes) or --format; import-csv is the same command. Columns are CSV "
                    "header names, MATLAB variables or struct fields (S.field), TDMS channels "
                    "(group/channel, or channel where unique; without a time channel, the "
                    "waveform's time track). The mapping is the same for every format.")
    p.add_argument("source", type=Path, metavar="FILE", help="acquisition file")
    p.add_argument("--out", type=Path, required=True,
                   help="bag folder to create (never overwritten; missing parents are created)")
    p.add_argument("--format", choices=["csv", "mat", "tdms"], help="default: by suffix")
    p.add_argument("--mapping", type=Path, help="mapping YAML (see rig_bridge.acquisition.mapping)")
    p.add_argument("--time-column", help="time column (default: time)")
    p.add_argument("--time-unit", choices=["s", "ms"])
    p.add_argument("--time-base", choices=["relative", "absolute"])
    p.add_argument("--start-ns", type=int, help="bag time [ns] of relative time 0")
    p.add_argument("--pads", type=int, help="number of pads (default 10)")
    p.add_argument(
        "--column", action="append", default=[], metavar="FIELD=COL[,COL...][:UNIT]",
        help="map a field (ammeter_current_a, supply_voltage_v, load_cell_force_n, "
             "displacement_m, supply_command_v, actuator_force_n) to columns; repeatable")
    p.add_argument("--delimiter", help="CSV: field delimiter, e.g. ';' or tab "
                                       "(default: whichever of ',', ';', tab splits the header)")
    p.add_argument("--decimal", choices=[".", ","], default=".",
                   help="CSV: decimal mark (default '.'; ',' for 0,5)")
    p.add_argument("--encoding", help="CSV: text encoding, e.g. cp1252 (default: by byte-order "
                                      "mark, UTF-16 by its zero bytes, else UTF-8)")
    p.set_defaults(func=_import)

    p = bag_sub.add_parser("synth", help="synthesise a labelled reference recording from a model")
    p.add_argument("--out", type=Path, required=True, help="bag folder to create")
    p.add_argument("--model", default="magnetic_circuit",
                   help="electromagnetic model (default: magnetic_circuit, the shipped reference "
                        "bag's; flux_map is the default configuration's, fem the complete model)")
    p.add_argument("--rate", type=float, default=1000.0, help="acquisition rate [Hz]")
    p.add_argument("--seed", type=int, default=1, help="noise seed")
    p.add_argument("--config", type=Path, default=None, help="rig configuration YAML")
    p.set_defaults(func=_synth)

    from . import play_cli, record_cli  # argument definitions only; no rclpy at import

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


def _import(args: argparse.Namespace) -> int:
    import sys

    from .acquisition import Mapping, import_acquisition, load_mapping, parse_column_option
    from .writer import Terminated, sigterm_raises

    mapping = load_mapping(args.mapping) if args.mapping else Mapping()
    for name in ("time_column", "time_unit", "time_base", "start_ns", "pads"):
        if getattr(args, name) is not None:
            setattr(mapping, name, getattr(args, name))
    for item in args.column:
        name, cmap = parse_column_option(item, str(args.source))
        mapping.fields[name] = cmap
    delimiter = {"tab": "\t", "\\t": "\t"}.get(args.delimiter, args.delimiter)
    try:
        with sigterm_raises():  # a stopped import removes its partial bag
            counts = import_acquisition(args.source, args.out, mapping, format=args.format,
                                        delimiter=delimiter, decimal=args.decimal,
                                        encoding=args.encoding)
    except Terminated as stop:
        print(f"magbrake: error: {args.source}: import stopped by SIGTERM; nothing written to "
              f"{args.out}", file=sys.stderr)
        return int(stop.code or 1)
    listed = ", ".join(f"{k}={v}" for k, v in counts.items())
    print(f"wrote {sum(counts.values())} messages to {args.out}: {listed}")
    return 0
