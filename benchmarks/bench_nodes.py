"""ROS 2 graph speed (issue 3, Performance): lockstep ticks per second with the nodes in
separate processes and in one process, and in real-time mode at 1 kHz the achieved rate,
overrun fraction and tick jitter; growth with pad count.

    .venv/bin/python benchmarks/bench_nodes.py [--pads 1,10,100] [--model lumped] [--quick]

Each case starts `magbrake_sim.nodes.rig` in its own ROS domain (discovery limited to
localhost) and listens to /magbrake/clock/tick from this process: ticks per second are counted
between the first and the last tick received, jitter is the error of each tick interval
against the tick length (real-time mode). The graph is stopped by SIGINT to its process group.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
DOMAIN_ID = 87  # apart from the test suites' domains


def _rig_config(pads: int, model: str, folder: Path) -> Path:
    data = yaml.safe_load((REPO / "config" / "default.yaml").read_text())
    data["pads"]["count"] = pads
    data["electromagnetic"]["model"] = model
    # Paths in the default configuration are relative to config/.
    data["electromagnetic"]["table"]["file"] = str(REPO / "config" / "default_inductance_table.csv")
    path = folder / f"rig_{pads}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


class TickListener:
    """Receives /magbrake/clock/tick in a thread and keeps the wall time of each tick."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from magbrake_msgs.msg import Tick
        from magbrake_sim.nodes.qos import qos_of
        from magbrake_sim.nodes.topics import TICK

        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node("bench_tick_listener", context=self.context)
        self.arrivals: list[tuple[int, float]] = []
        self.node.create_subscription(Tick, TICK.name, self._on_tick, qos_of(TICK))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except ExternalShutdownException:
            pass  # close() shut the context down

    def _on_tick(self, msg) -> None:
        self.arrivals.append((int(msg.tick), time.monotonic()))

    def reset(self) -> None:
        self.arrivals = []

    def close(self) -> None:
        self.context.try_shutdown()  # wakes the spinning executor so its thread ends
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()


def run_case(listener: TickListener, config: Path, *, one_process: bool, mode: str, dt_s: float,
             duration_s: float, out: Path, timeout_s: float = 600.0) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    cmd = [sys.executable, "-m", "magbrake_sim.nodes.rig", "--quiet", "--config", str(config),
           "--mode", mode, "--dt", str(dt_s), "--duration", str(duration_s), "--out", str(out),
           "--no-plot"]
    if one_process:
        cmd.append("--one-process")
    listener.reset()
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=30)
    time.sleep(0.2)
    arrivals = sorted(listener.arrivals)
    ticks = np.array([a[0] for a in arrivals])
    wall = np.array([a[1] for a in arrivals])
    result = {"ticks_received": int(ticks.size), "returncode": proc.returncode}
    if ticks.size > 2:
        result["ticks_per_s"] = float((ticks[-1] - ticks[0]) / (wall[-1] - wall[0]))
        intervals = np.diff(wall) / np.maximum(np.diff(ticks), 1)
        error = np.abs(intervals - dt_s)
        result["jitter_p50_s"] = float(np.percentile(error, 50))
        result["jitter_p99_s"] = float(np.percentile(error, 99))
    summary_path = out / "summary.json"
    if summary_path.exists():
        import json
        clock = json.loads(summary_path.read_text()).get("clock", {})
        result["achieved_rate_factor"] = clock.get("achieved_rate_factor")
        result["overrun_fraction"] = (clock.get("overruns", 0) / max(clock.get("ticks", 1), 1))
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pads", default="1,10,100")
    parser.add_argument("--model", default="lumped")
    parser.add_argument("--quick", action="store_true", help="shorter runs")
    args = parser.parse_args()
    listener = TickListener()
    rows = []
    scale = 0.3 if args.quick else 1.0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        print(f"{'pads':>5s} {'layout':10s} {'mode':9s} {'ticks/s':>9s} {'rate':>6s} "
              f"{'overruns':>9s} {'jit p50':>9s} {'jit p99':>9s}")
        for pads in [int(p) for p in args.pads.split(",")]:
            config = _rig_config(pads, args.model, folder)
            cases = [(False, "lockstep", 0.3), (True, "lockstep", 1.0), (False, "realtime", 1.0),
                     (True, "realtime", 1.0)]
            for one_process, mode, duration in cases:
                out = folder / f"out_{pads}_{one_process}_{mode}"
                r = run_case(listener, config, one_process=one_process, mode=mode, dt_s=1e-3,
                             duration_s=duration * scale, out=out)
                layout = "one" if one_process else "separate"
                rows.append((pads, layout, mode, r))
                fmt = lambda v, f: (f % v) if isinstance(v, (int, float)) else "-"  # noqa: E731
                print(f"{pads:5d} {layout:10s} {mode:9s} {fmt(r.get('ticks_per_s'), '%9.1f')} "
                      f"{fmt(r.get('achieved_rate_factor'), '%6.3f') if mode == 'realtime' else '     -'} "
                      f"{fmt(r.get('overrun_fraction'), '%9.3f') if mode == 'realtime' else '        -'} "
                      f"{fmt(r.get('jitter_p50_s', 0) * 1e3, '%7.3fms') if mode == 'realtime' else '        -'} "
                      f"{fmt(r.get('jitter_p99_s', 0) * 1e3, '%7.3fms') if mode == 'realtime' else '        -'}",
                      flush=True)
    listener.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
