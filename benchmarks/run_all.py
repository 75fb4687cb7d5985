"""Run every benchmark and print its figures (``make bench``).

    .venv/bin/python benchmarks/run_all.py [--quick]

Each benchmark prints its own table; the recorded figures, with the command that produced
them, are kept in benchmarks/results_{core,nodes,bridge,fem}.md. Benchmarks are never tests: the
machines are shared, so figures are ratios measured side by side within one run.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    quick = "--quick" in sys.argv[1:]
    runs = [
        ["bench_core.py", "--pads", "1,10" if quick else "1,10,100",
         "--repeat", "1" if quick else "3"],
        ["bench_nodes.py"] + (["--quick", "--pads", "1,10"] if quick else []),
        ["bench_bridge.py"] + (["--quick"] if quick else []),
        ["bench_fem.py"] + (["--quick"] if quick else []),
    ]
    status = 0
    for script, *args in runs:
        print(f"\n=== {script} {' '.join(args)}", flush=True)
        status |= subprocess.call([sys.executable, str(HERE / script), *args])
    return status


if __name__ == "__main__":
    sys.exit(main())
