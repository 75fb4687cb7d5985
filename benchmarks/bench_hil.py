"""Hardware in the loop: an external controller process (benchmarks/hil_controller.py: plain
rclpy, no magbrake code) closes a current loop at 1 kHz against the real-time rig, 10 pads,
default model, and reports what it sees: readings per second, command-to-reading latency
(publishing a command to receiving the first circuit state with that command in force) and
reading latency (from the reading's due time on the rig's schedule to its arrival); the rig's
overruns per 1000 ticks and achieved rate factor come from its /diagnostics.

    .venv/bin/python benchmarks/bench_hil.py [--layouts single,graph,graph-one-process]
        [--rounds 3] [--duration 20] [--hog 0] [--priority 50]

Layouts, alternated within each round so that the shared machine's load affects them alike:
``single`` (``rig --mode realtime --no-sequence``: the default real-time layout, one node steps
the coupled rig), ``graph`` (``--layout graph``: one process per node) and
``graph-one-process`` (``--layout graph --one-process``: the nodes composed in one process,
one executor). ``--hog N`` runs N busy-loop processes beside (a CPU hog per core: 2).
``--priority`` is the single layout's SCHED_FIFO priority (0: normal scheduling); the
controller runs at normal priority unless ``--controller-priority`` is given (chrt).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOMAIN_ID = 88  # apart from the test suites' and bench_nodes' domains
LAYOUTS = {
    "single": ["--mode", "realtime", "--no-sequence"],
    "graph": ["--mode", "realtime", "--no-sequence", "--layout", "graph"],
    "graph-one-process": ["--mode", "realtime", "--no-sequence", "--layout", "graph",
                          "--one-process"],
}
STOP_TIMEOUT_S = 20.0
# The machine's own floor: a process at the rig's priority that only sleeps to each 1 ms
# deadline (a cyclictest in Python) and counts its wake-ups later than one period.
FLOOR_PROBE = """
import json, os, sys, time
priority, duration_s = int(sys.argv[1]), float(sys.argv[2])
if priority:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
period, late = 1e-3, []
start = time.monotonic()
for k in range(1, int(duration_s / period) + 1):
    due = start + k * period
    wait = due - time.monotonic()
    if wait > 0:
        time.sleep(wait)
    late.append(time.monotonic() - due)
late.sort()
n = len(late)
print(json.dumps({"wakeups": n, "late_over_period": sum(x > period for x in late),
                  "p50_ms": 1e3 * late[n // 2], "p99_ms": 1e3 * late[int(0.99 * n)],
                  "max_ms": 1e3 * late[-1]}))
"""


def _hog() -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", "while True: pass"],
                            start_new_session=True)


def _stop_group(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            return
    try:
        proc.wait(timeout=STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def run_case(layout: str, duration_s: float, priority: int, controller_priority: int,
             workdir: Path, model: str | None, src: str | None = None) -> dict:
    """One case; ``src``: a source tree (its ``src`` folder) to run the rig from instead of
    this one (the baseline of a side-by-side comparison)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    if src:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, (src, env.get("PYTHONPATH"))))
    rig_args = [sys.executable, "-m", "magbrake_sim.nodes.rig", "--quiet", *LAYOUTS[layout],
                "--realtime-priority", str(priority)]
    if model:
        rig_args += ["--model", model]
    log = open(workdir / f"rig_{layout}{'_baseline' if src else ''}.log", "w")
    rig = subprocess.Popen(rig_args, env=env, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                           start_new_session=True)
    out = workdir / f"controller_{layout}.json"
    controller = [sys.executable, str(REPO / "benchmarks" / "hil_controller.py"),
                  "--duration", str(duration_s), "--out", str(out)]
    if controller_priority > 0:
        controller = ["chrt", "-f", str(controller_priority), *controller]
    try:
        subprocess.run(controller, env=env, cwd=REPO, timeout=duration_s + 180, check=True)
    finally:
        _stop_group(rig)
        log.close()
    return json.loads(out.read_text())


def run_floor(duration_s: float, priority: int) -> dict:
    out = subprocess.run([sys.executable, "-c", FLOOR_PROBE, str(priority), str(duration_s)],
                         capture_output=True, text=True, check=True,
                         timeout=duration_s + 60).stdout
    return json.loads(out)


def _floor_row(s: dict) -> str:
    return (f"| floor (sleep to 1 ms deadlines) | - | - | "
            f"{1000 * s['late_over_period'] / s['wakeups']:.1f} | - | - | - | "
            f"{s['p50_ms']:.3f} | {s['p99_ms']:.3f} |")


def _row(layout: str, s: dict) -> str:
    c, r = s["command_to_reading"], s["reading_latency"]
    ticks = s.get("rig_ticks_measured") or 0
    overruns = s.get("rig_overruns_measured")
    per_1000 = f"{1000 * overruns / ticks:.1f}" if ticks and overruns is not None else "-"

    def fmt(value: float | None) -> str:
        return "-" if value is None else f"{value:.3f}"
    return (f"| {layout} | {s['readings_per_s']:.1f} | "
            f"{fmt(s.get('rig_achieved_rate_factor'))} | {per_1000} | {fmt(c['p50_ms'])} | "
            f"{fmt(c['p99_ms'])} | {fmt(c['max_ms'])} | {fmt(r['p50_ms'])} | "
            f"{fmt(r['p99_ms'])} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--layouts", default="single,graph,graph-one-process")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0, help="measured wall time per "
                        "case [s]")
    parser.add_argument("--hog", type=int, default=0, help="busy-loop processes beside")
    parser.add_argument("--priority", type=int, default=50, help="single layout's SCHED_FIFO "
                        "priority (0: normal)")
    parser.add_argument("--controller-priority", type=int, default=0)
    parser.add_argument("--model", default=None, help="EM model (default: the configuration's)")
    parser.add_argument("--floor", action="store_true", help="each round also measures the "
                        "machine's floor: wake-ups of a bare 1 kHz loop at the rig's priority "
                        "later than one period (the overruns column) and their lateness (the "
                        "reading latency columns)")
    parser.add_argument("--baseline-src", default=None, help="another tree's src folder (e.g. "
                        "`git archive HEAD | tar -x -C /tmp/base`, then /tmp/base/src): "
                        "each layout also runs from it, alternated, as '<layout>@baseline'")
    args = parser.parse_args()
    layouts = args.layouts.split(",")
    hogs = [_hog() for _ in range(args.hog)]
    print(f"10 pads, model {args.model or 'default'}, 1 ms tick, rate factor 1, {args.hog} "
          f"CPU hogs, single-layout priority {args.priority}, controller priority "
          f"{args.controller_priority}, {args.duration:g} s per case")
    print("| layout | readings/s | rate factor | overruns /1000 ticks | cmd->reading p50 ms | "
          "p99 ms | max ms | reading latency p50 ms | p99 ms |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    try:
        with tempfile.TemporaryDirectory(prefix="bench_hil-") as tmp:
            for _ in range(args.rounds):
                if args.floor:
                    print(_floor_row(run_floor(args.duration, args.priority)), flush=True)
                for layout in layouts:
                    for src in ([None, args.baseline_src] if args.baseline_src else [None]):
                        stats = run_case(layout, args.duration, args.priority,
                                         args.controller_priority, Path(tmp), args.model, src)
                        print(_row(layout + ("@baseline" if src else ""), stats), flush=True)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


if __name__ == "__main__":
    main()
