"""``magbrake`` command line: ``simulate`` (in process), and the subcommands that other
parts of the project register (``fem``, ``rig``, ``bag``, ``validate``).

Each part owns its subcommands: a module listed in ``_PLUGINS`` exposes
``register(subparsers)`` that adds its parsers and sets ``func`` on them. A part that is not
installed (or fails to import) simply does not show up, so the core CLI never depends on ROS.
"""
from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from .errors import MagbrakeError

# (module, attribute) pairs; each ``register(subparsers)`` adds one or more subcommands.
_PLUGINS = [
    ("magbrake_sim.simulate_cli", "register"),
    ("magbrake_sim.fem.cli", "register"),
    ("magbrake_sim.nodes.cli", "register"),
    ("rig_bridge.cli", "register"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="magbrake",
        description="Emulator of railway magnetic track brake test rigs (SI units throughout).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name, attr in _PLUGINS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            # Only a missing optional part is skipped; a broken import elsewhere must show.
            if exc.name and module_name.startswith(exc.name):
                continue
            raise
        getattr(module, attr)(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except MagbrakeError as exc:
        print(f"magbrake: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
