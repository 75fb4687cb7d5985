"""ROS 2 graph speed (issue 3, Performance): lockstep ticks per second with the nodes in
separate processes and in one process, and in real-time mode at 1 kHz the achieved rate,
overrun fraction and tick jitter; growth with pad count; executors and lookahead side by side.

    .venv/bin/python benchmarks/bench_nodes.py [--pads 1,10,100] [--model lumped] [--quick]
        [--rounds N] [--no-compare] [--baseline-src DIR] [--cases NAME,...] [--no-pads]

Each case starts `magbrake_sim.nodes.rig` in its own ROS domain (discovery limited to
localhost) and listens from this process to /magbrake/clock/tick and the clock's latched
status. Ticks per second: from the first Tick message at or after ``WARMUP_TICKS`` (discovery
and the first ticks excluded) to the clock's FINISHED status, ticks completed over wall time.
In real-time mode a Tick message opens the ticks whose wall-clock time has come (several when
the graph is catching up): jitter is the error of each Tick interval, per tick it opened,
against the tick length; latency (p50, p99) is the clock's, from each tick's wall-clock time to
its last acknowledgement; achieved rate factor and overruns come from the
final clock status. The per-process CPU time of the graph's processes (from /proc) over the same
interval gives the CPU cost per tick. The graph is stopped by SIGINT to its process group.

Part 1 (10 pads) compares, alternating within each round so that the machine's load (shared,
2 cores) affects them alike: rclpy's default executor against the events executor, the clock
opening one tick at a time (lookahead 1) against a window of open ticks (lookahead 16, the
default), without and with the recorder (``rig --out``), and with ``--baseline-src DIR`` the
graph of another source tree (e.g. ``git archive <commit> | tar -x -C DIR``), started with
``PYTHONPATH=DIR/src`` and its own defaults; ``--cases`` picks some of them (names in CASES),
e.g. ``--cases baseline,now --rounds 8`` for a longer like-for-like comparison. Part 2 is the
pad-count table at the defaults.

``--own-work`` measures instead what the nodes themselves cost per tick, without transport or
scheduling (which dominate the figures above and make them vary with the machine's load): the
five participants are built in one process and driven by a synchronous bus that replaces DDS
delivery. Every publication still goes through rclpy's ``publish`` (message conversion and
serialisation, to a topic without subscribers) and is delivered from its bytes, as a message
rclpy deserialises (what a subscription's conversion does) or, to a raw subscription, as the
bytes themselves, one callback at a time;
Ticks open 8 ticks at a time, as the clock does. CPU time per tick is the thread time of the
callbacks, by the node whose callback ran (its publications included, the bus's own
serialisation excluded). With ``--baseline-src`` the same bus drives the other tree's nodes,
alternating, and the final circuit currents of both are compared (the bus is deterministic).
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
WARMUP_TICKS = 20  # ticks excluded at the start (discovery, first re-sends)
# Simulated seconds per case. The graph runs on after the test sequence finished (1.7 s
# simulated; stop_when_finished off): a run under two seconds of wall time sometimes ended
# before this process's listener had discovered it (no Tick seen: the case had no figure).
RUN_S = 4.0


def _rig_config(pads: int, model: str, folder: Path) -> Path:
    data = yaml.safe_load((REPO / "config" / "default.yaml").read_text())
    data["pads"]["count"] = pads
    data["electromagnetic"]["model"] = model
    # Paths in the default configuration are relative to config/.
    data["electromagnetic"]["table"]["file"] = str(REPO / "config" / "default_inductance_table.csv")
    path = folder / f"rig_{pads}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _params_running_on(tree: Path, folder: Path) -> Path:
    """``tree``'s own ROS parameter file with the clock's ``stop_when_finished`` off (what
    ``rig --keep-running`` does; older trees lack that option), see RUN_S."""
    params = yaml.safe_load((tree / "config" / "rig.params.yaml").read_text())
    params["clock"]["ros__parameters"]["stop_when_finished"] = False
    path = folder / f"{'baseline' if tree != REPO else 'now'}.params.yaml"
    path.write_text(yaml.safe_dump(params))
    return path


def _group_cpu_s(pgid: int) -> float:
    """User + system CPU time of the live processes of process group ``pgid`` [s]."""
    from magbrake_sim.nodes.rig import process_group

    return sum(cpu for _, _, cpu in process_group(pgid))


class Listener:
    """Receives /magbrake/clock/tick and the clock status in a thread."""

    arrivals: list[tuple[int, float]]  # (tick, monotonic time [s])
    start: tuple | None  # (tick, time, group CPU) of the first timed tick
    end: tuple | None  # (tick, time, group CPU, status) when the clock finished

    def __init__(self) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from magbrake_msgs.msg import ClockStatus, Tick
        from magbrake_sim.nodes.qos import qos_of
        from magbrake_sim.nodes.topics import CLOCK_STATUS, TICK

        self.finished_state = ClockStatus.STATE_FINISHED
        self.context = Context()
        rclpy.init(context=self.context, domain_id=DOMAIN_ID)
        self.node = rclpy.create_node("bench_tick_listener", context=self.context)
        self.pgid: int | None = None
        self.reset()
        self.node.create_subscription(Tick, TICK.name, self._on_tick, qos_of(TICK))
        self.node.create_subscription(ClockStatus, CLOCK_STATUS.name, self._on_status,
                                      qos_of(CLOCK_STATUS))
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
        now = time.monotonic()
        self.arrivals.append((int(msg.tick), now))
        if self.start is None and msg.tick >= WARMUP_TICKS and self.pgid is not None:
            self.start = (int(msg.tick), now, _group_cpu_s(self.pgid))

    def _on_status(self, msg) -> None:
        if msg.state == self.finished_state and self.end is None and self.pgid is not None:
            self.end = (int(msg.tick), time.monotonic(), _group_cpu_s(self.pgid), msg)

    def reset(self) -> None:
        self.arrivals = []
        self.start = None
        self.end = None

    def close(self) -> None:
        self.context.try_shutdown()  # wakes the spinning executor so its thread ends
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()


def run_case(listener: Listener, config: Path, *, one_process: bool, mode: str, dt_s: float,
             duration_s: float, executor: str = "events", lookahead: int | None = None,
             record: bool = False, out: Path | None = None, baseline_src: Path | None = None,
             extra_env: dict[str, str] | None = None, timeout_s: float = 240.0,
             rate_factor: float | None = None) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               **(extra_env or {}))
    cmd = [sys.executable, "-m", "magbrake_sim.nodes.rig", "--quiet", "--config", str(config),
           "--mode", mode, "--dt", str(dt_s), "--duration", str(duration_s),
           "--params", str(_params_running_on(baseline_src or REPO, config.parent))]
    if baseline_src is not None:  # another tree: its own options and defaults
        env["PYTHONPATH"] = str(baseline_src / "src")
    else:
        cmd += ["--executor", executor]
    if rate_factor is not None:
        cmd += ["--rate-factor", str(rate_factor)]
    if lookahead is not None and baseline_src is None:
        cmd += ["--lookahead", str(lookahead)]
    if record and out is not None:
        cmd += ["--out", str(out), "--no-plot"]
    if one_process:
        cmd.append("--one-process")
    listener.reset()
    proc = subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    listener.pgid = proc.pid
    timed_out = False
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:  # e.g. a participant DDS never matched (see results)
        timed_out = True
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=30)
    time.sleep(0.2)
    listener.pgid = None
    result: dict = {"returncode": proc.returncode, "timed_out": timed_out}
    if listener.start is not None and listener.end is not None:
        k0, t0, c0 = listener.start
        k1, t1, c1, status = listener.end
        result["ticks_per_s"] = (k1 - k0) / (t1 - t0)
        result["cpu_ms_per_tick"] = 1e3 * (c1 - c0) / max(k1 - k0, 1)
        result["achieved_rate_factor"] = status.achieved_rate_factor
        result["overrun_fraction"] = status.overruns / max(status.tick, 1)
        if getattr(status, "latency_p50_s", 0.0) > 0.0:  # trees before 2026-12-13 leave it 0
            result["latency_p50_s"] = status.latency_p50_s
            result["latency_p99_s"] = status.latency_p99_s
    arrivals = sorted(listener.arrivals)
    if mode == "realtime" and len(arrivals) > 2:
        ticks = np.array([a[0] for a in arrivals])
        wall = np.array([a[1] for a in arrivals])
        keep = ticks >= WARMUP_TICKS
        intervals = np.diff(wall[keep]) / np.maximum(np.diff(ticks[keep]), 1)
        error = np.abs(intervals - dt_s)
        result["jitter_p50_s"] = float(np.percentile(error, 50))
        result["jitter_p99_s"] = float(np.percentile(error, 99))
    return result


OWN_WORK_TICKS = 1500  # ticks driven by the synchronous bus (1.5 s simulated: both detachments)
OWN_WORK_OPEN = 8  # ticks opened per Tick, as the clock does with its window
OUTLIER_FACTOR = 5.0  # an 8-tick window costing more than this times the median compiled code


def own_work_child(config: Path, ticks: int) -> dict:
    """Drive the five participants of this interpreter's magbrake_sim through a synchronous
    bus (see the module docstring); returns thread CPU per tick, by node."""
    import collections
    import json as _json  # noqa: F401  (kept local: the child prints JSON)

    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message

    from magbrake_msgs.msg import Tick
    from magbrake_sim.nodes.em_solver import EmSolverNode
    from magbrake_sim.nodes.pad_dynamics import PadDynamicsNode
    from magbrake_sim.nodes.rig_sensors import RigSensorsNode
    from magbrake_sim.nodes.supply_circuit import SupplyCircuitNode
    from magbrake_sim.nodes.test_sequence import TestSequenceNode
    from magbrake_sim.nodes.topics import TICK

    rclpy.init(domain_id=DOMAIN_ID)
    cfg = [Parameter("config_file", value=str(config))]
    circuit = SupplyCircuitNode(parameter_overrides=cfg)
    nodes = {"supply_circuit": circuit,
             "em_solver": EmSolverNode(parameter_overrides=cfg),
             "pad_dynamics": PadDynamicsNode(parameter_overrides=cfg),
             "rig_sensors": RigSensorsNode(parameter_overrides=[]),
             "test_sequence": TestSequenceNode(parameter_overrides=cfg)}
    receivers: dict[str, list] = collections.defaultdict(list)  # topic -> (node, type, callback)
    for name, node in nodes.items():
        for sub in node.subscriptions:
            receivers[sub.topic_name].append((name, None if sub.raw else sub.msg_type,
                                              sub.callback))
    queue: collections.deque = collections.deque()
    cpu: collections.Counter[str] = collections.Counter()
    bus = [0]  # thread time of the bus's own serialisation, not the nodes' work

    for node in nodes.values():
        for pub in node.publishers:
            real = pub.publish

            def publish(msg, _real=real, _topic=pub.topic_name):
                _real(msg)
                if receivers.get(_topic):
                    start = time.thread_time_ns()
                    queue.append((_topic, serialize_message(msg)))
                    bus[0] += time.thread_time_ns() - start
            # the bus routes every publication (method-assign: the wrapper replaces publish)
            pub.publish = publish  # type: ignore[method-assign]

    def deliver(topic: str, data: bytes) -> None:
        for name, msg_type, callback in receivers[topic]:
            bus[0] = 0
            start = time.thread_time_ns()
            callback(data if msg_type is None else deserialize_message(data, msg_type))
            cpu[name] += time.thread_time_ns() - start - bus[0]

    def open_to(tick: int) -> None:
        msg = Tick(tick=tick, dt_s=1e-3)
        msg.header.stamp.sec, msg.header.stamp.nanosec = tick // 1000, (tick % 1000) * 1_000_000
        deliver(TICK.name, serialize_message(msg))
        while queue:
            deliver(*queue.popleft())

    open_to(0)
    opened = 2 * OWN_WORK_OPEN
    windows = []  # (thread time, by node) of each Tick's 8 ticks
    while opened <= ticks:
        cpu.clear()
        start = time.thread_time_ns()
        open_to(opened)
        windows.append((time.thread_time_ns() - start, dict(cpu)))
        opened += OWN_WORK_OPEN
    # Windows in which a model compiled a code path on first use (numba, seconds) are not
    # per-tick work: drop those far above the median.
    windows = [(sum(by.values()), by) for _, by in windows]  # without the bus's serialisation
    typical = float(np.median([w for w, _ in windows]))
    kept = [(w, by) for w, by in windows if w <= OUTLIER_FACTOR * typical]
    n_ticks = OWN_WORK_OPEN * len(kept)
    by_node: collections.Counter[str] = collections.Counter()
    for _, by in kept:
        by_node.update(by)
    result = {"ticks": min(node.done_tick for node in nodes.values()),
              "cpu_us_per_tick": sum(w for w, _ in kept) / 1e3 / n_ticks,
              "windows_dropped": len(windows) - len(kept),
              "by_node_us": {k: v / 1e3 / n_ticks for k, v in by_node.items()},
              "final_branch_currents": [float(x) for x in circuit.j]}
    for node in nodes.values():
        node.destroy_node()
    rclpy.shutdown()
    return result


def own_work(config: Path, rounds: int, baseline_src: Path | None) -> None:
    """The nodes' own work per tick (``--own-work``), this tree and the baseline alternating."""
    import json

    trees = [("now", None)] + ([("baseline", baseline_src)] if baseline_src is not None else [])
    print(f"\nNodes' own work per tick (synchronous bus, {OWN_WORK_TICKS} ticks, 10 pads); "
          f"load average {os.getloadavg()[0]:.1f}")
    runs: dict[str, list[dict]] = {name: [] for name, _ in trees}
    for r in range(rounds):
        for name, src in trees:
            env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID),
                       ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
            if src is not None:
                env["PYTHONPATH"] = str(src / "src")
            out = subprocess.run([sys.executable, __file__, "--own-work-child", str(config)],
                                 env=env, cwd=REPO, capture_output=True, text=True, check=True)
            res = json.loads(out.stdout.strip().splitlines()[-1])
            runs[name].append(res)
            nodes = "  ".join(f"{k} {v:.0f}" for k, v in sorted(res["by_node_us"].items()))
            print(f"{r} {name:9s} {res['cpu_us_per_tick']:7.1f} µs/tick  ({nodes}; "
                  f"{res['windows_dropped']} windows dropped)  load {os.getloadavg()[0]:.1f}",
                  flush=True)
    for name, rs in runs.items():
        per_tick = sorted(x["cpu_us_per_tick"] for x in rs)
        print(f"{name:9s} median {per_tick[len(per_tick) // 2]:.1f} µs/tick "
              f"(range {per_tick[0]:.1f}-{per_tick[-1]:.1f})")
    if "baseline" in runs:
        same = (runs["now"][0]["final_branch_currents"]
                == runs["baseline"][0]["final_branch_currents"])
        print(f"final circuit currents identical to the baseline's: {same}")


def _fmt(value, fmt: str, scale: float = 1.0) -> str:
    return fmt % (value * scale) if isinstance(value, (int, float)) else "-"


# Part 1's cases: name -> (executor, lookahead, recorder, environment). "baseline" is the
# graph of --baseline-src at its own defaults.
CASES: dict[str, tuple[str, int, bool, dict[str, str]]] = {
    "baseline": ("baseline", 0, False, {}),
    "baseline-recorder": ("baseline", 0, True, {}),
    "default-1": ("default", 1, False, {}),
    "events-1": ("events", 1, False, {}),
    "default-16": ("default", 16, False, {}),
    "now": ("events", 16, False, {}),
    "now-recorder": ("events", 16, True, {}),
    "now-32": ("events", 32, False, {}),
    "now-64": ("events", 64, False, {}),
}
DEFAULT_CASES = ["baseline", "default-1", "events-1", "default-16", "now", "now-recorder"]


def compare(listener: Listener, config: Path, duration_s: float, rounds: int,
            folder: Path, baseline_src: Path | None, names: list[str]) -> None:
    """Part 1: executor x lookahead (x recorder), 10 pads, separate processes, lockstep."""
    names = [n for n in names if n != "baseline" or baseline_src is not None]
    print("\nPart 1: separate processes, lockstep, 10 pads; "
          f"{rounds} round(s), cases alternating; load average {os.getloadavg()[0]:.1f}")
    print(f"{'case':14s} {'executor':9s} {'lookahead':>9s} {'recorder':>8s} {'ticks/s':>9s} "
          f"{'CPU/tick':>9s} {'load':>5s}")
    results: dict[str, list[tuple[float, float]]] = {n: [] for n in names}
    for r in range(rounds):
        for name in names:
            executor, lookahead, record, extra_env = CASES[name]
            res = run_case(listener, config, one_process=False, mode="lockstep", dt_s=1e-3,
                           duration_s=duration_s * (0.3 if executor == "default" else 1.0),
                           executor=executor, lookahead=lookahead, record=record,
                           out=folder / f"cmp_{r}_{name}", extra_env=extra_env,
                           baseline_src=baseline_src if executor == "baseline" else None)
            if "ticks_per_s" in res:
                results[name].append((res["ticks_per_s"], res["cpu_ms_per_tick"]))
            missing = _missing(res)
            print(f"{name:14s} {executor:9s} {lookahead:9d} {('yes' if record else 'no'):>8s} "
                  f"{_fmt(res.get('ticks_per_s'), '%9.1f')} "
                  f"{_fmt(res.get('cpu_ms_per_tick'), '%7.2fms')} {os.getloadavg()[0]:5.1f}"
                  f"{missing}", flush=True)
    if rounds > 1:
        print("\nmedian over the rounds (range):")
        for name, runs in results.items():
            if runs:
                ticks, cpu = np.array(runs).T
                print(f"{name:14s} {np.median(ticks):7.1f} ticks/s ({ticks.min():.0f}-"
                      f"{ticks.max():.0f})  {np.median(cpu):5.2f} ms CPU/tick "
                      f"({cpu.min():.2f}-{cpu.max():.2f})")


def pad_table(listener: Listener, pads_list: list[int], model: str, scale: float,
              folder: Path) -> None:
    """Part 2: pad count x layout x mode at the defaults (events executor, lookahead 16)."""
    print(f"\nPart 2: defaults; load average {os.getloadavg()[0]:.1f}")
    print(f"{'pads':>5s} {'layout':10s} {'mode':9s} {'ticks/s':>9s} {'CPU/tick':>9s} "
          f"{'rate':>6s} {'overruns':>9s} {'jit p50':>9s} {'jit p99':>9s} {'lat p50':>9s} "
          f"{'lat p99':>9s} {'load':>5s}")
    for pads in pads_list:
        config = _rig_config(pads, model, folder)
        for one_process, mode in [(False, "lockstep"), (True, "lockstep"), (False, "realtime"),
                                  (True, "realtime")]:
            r = run_case(listener, config, one_process=one_process, mode=mode, dt_s=1e-3,
                         duration_s=RUN_S * scale)
            rt = mode == "realtime"
            print(f"{pads:5d} {('one' if one_process else 'separate'):10s} {mode:9s} "
                  f"{_fmt(r.get('ticks_per_s'), '%9.1f')} "
                  f"{_fmt(r.get('cpu_ms_per_tick'), '%7.2fms')} "
                  f"{_fmt(r.get('achieved_rate_factor'), '%6.3f') if rt else '     -'} "
                  f"{_fmt(r.get('overrun_fraction'), '%9.3f') if rt else '        -'} "
                  f"{_fmt(r.get('jitter_p50_s'), '%7.3fms', 1e3) if rt else '        -'} "
                  f"{_fmt(r.get('jitter_p99_s'), '%7.3fms', 1e3) if rt else '        -'} "
                  f"{_fmt(r.get('latency_p50_s'), '%7.3fms', 1e3) if rt else '        -'} "
                  f"{_fmt(r.get('latency_p99_s'), '%7.3fms', 1e3) if rt else '        -'} "
                  f"{os.getloadavg()[0]:5.1f}{_missing(r)}", flush=True)


def _missing(res: dict) -> str:
    """Why a case has no figure (empty when it has one)."""
    if "ticks_per_s" in res:
        return ""
    if res.get("timed_out"):
        return ("  (no figure: timed out, stopped with SIGINT; the clock's status says who it "
                "waited for)")
    return f"  (no figure: exit code {res['returncode']}, start or end not seen)"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pads", default="1,10,100")
    parser.add_argument("--model", default="lumped")
    parser.add_argument("--quick", action="store_true", help="shorter runs (0.3 s simulated)")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of part 1")
    parser.add_argument("--no-compare", action="store_true", help="skip part 1")
    parser.add_argument("--baseline-src", type=Path, default=None,
                        help="part 1 also runs the graph of this source tree (its src/)")
    parser.add_argument("--cases", default=",".join(DEFAULT_CASES),
                        help="part 1's cases, alternating in each round: " + ", ".join(CASES))
    parser.add_argument("--no-pads", action="store_true", help="skip part 2")
    parser.add_argument("--own-work", action="store_true", help="only the nodes' own work per "
                        "tick (synchronous bus, no DDS delivery), --rounds times")
    parser.add_argument("--own-work-child", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.own_work_child is not None:
        import json
        print(json.dumps(own_work_child(args.own_work_child, OWN_WORK_TICKS)))
        return 0
    if args.own_work:
        with tempfile.TemporaryDirectory() as tmp:
            own_work(_rig_config(10, args.model, Path(tmp)), args.rounds, args.baseline_src)
        return 0
    listener = Listener()
    scale = 0.3 if args.quick else 1.0
    print(f"{os.cpu_count()} cores, load average {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not args.no_compare:
            names = [n.strip() for n in args.cases.split(",") if n.strip()]
            unknown = sorted(set(names) - set(CASES))
            if unknown:
                parser.error(f"--cases: unknown {', '.join(unknown)} (known: {', '.join(CASES)})")
            compare(listener, _rig_config(10, args.model, folder), RUN_S * scale, args.rounds,
                    folder, args.baseline_src, names)
        if not args.no_pads:
            pad_table(listener, [int(p) for p in args.pads.split(",")], args.model, scale, folder)
    listener.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
