"""The real-time rig's tick in process: thread CPU time per tick of ``RealtimeRigNode._advance``
(step the coupled rig, fill and publish circuit state, pad state, readings and /clock) and of
``Rig.step`` alone, 10 pads, default model. Each figure is the median of 8 batches of 1000
ticks in a fresh process; with ``--baseline-src`` the same measurement runs from another tree,
the processes alternated, so that the ratio is measured side by side.

    .venv/bin/python benchmarks/bench_tick.py [--pairs 3] [--baseline-src /tmp/base/src]

(``git archive REV | tar -x -C /tmp/base`` makes a baseline tree.)
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOMAIN_ID = 89  # apart from the tests' and the other benchmarks' domains

MEASURE = """
import json, os, statistics, time
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from magbrake_sim.nodes.realtime_rig import RealtimeRigNode

def median_us(run, batches=8, ticks=1000):
    run(300)
    times = []
    for _ in range(batches):
        start = time.thread_time()
        run(ticks)
        times.append((time.thread_time() - start) / ticks * 1e6)
    return statistics.median(times)

rclpy.init()
node = RealtimeRigNode(parameter_overrides=[Parameter("autostart", value=False)])
node.trigger_configure()
node.trigger_activate()
for name in node._listened:  # what a controller subscribes to, and a /clock user
    node._listened[name] = name in ("clock", "circuit", "pads", "readings")
tick = [node.tick]

def advance(n):
    for _ in range(n):
        tick[0] += 1
        node._advance(tick[0])

rig, force = node.rig, np.zeros(node.n)
state = [node.state]

def step(n):
    for _ in range(n):
        state[0] = rig.step(state[0], 1e-3, 24.0, force)

print(json.dumps({"advance_us": median_us(advance), "rig_step_us": median_us(step)}))
node.destroy_node()
rclpy.shutdown()
"""


def measure(src: str | None) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if src:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, (src, env.get("PYTHONPATH"))))
    out = subprocess.run([sys.executable, "-c", MEASURE], env=env, cwd=REPO, check=True,
                         capture_output=True, text=True, timeout=600).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--baseline-src", default=None, help="another tree's src folder")
    args = parser.parse_args()
    print("| tree | _advance µs/tick | Rig.step µs/tick |")
    print("|---|---:|---:|")
    for _ in range(args.pairs):
        for src in ([None, args.baseline_src] if args.baseline_src else [None]):
            r = measure(src)
            print(f"| {'baseline' if src else 'this tree'} | {r['advance_us']:.1f} | "
                  f"{r['rig_step_us']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
