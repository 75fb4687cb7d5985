"""``rig``: start the emulated rig from one parameter file (config/rig.params.yaml, which names
the rig configuration), in one of two layouts:

- ``graph`` (lockstep's only layout): one node per sub-model (clock, supply circuit, EM solver,
  pad dynamics, sensors, test sequence) exchanging each tick over DDS, each in its own process
  (default) or all in one process (``--one-process``): deterministic, distributable,
  inspectable topic by topic;
- ``single`` (real time's default): the ``realtime_rig`` node steps the coupled rig itself on the
  wall clock and only commands and readings cross DDS: 1 kHz with bounded latency for a
  controller in another process (benchmarks/results_nodes.md). ``--layout graph`` runs the
  graph in real time instead.

With ``--out DIR`` a recorder takes part in the lockstep exchange and, when the clock finishes,
writes timeseries.csv, summary.json and plot.png as ``magbrake simulate`` does. Ctrl-C (SIGINT
to the process group, or to this process alone, or SIGTERM) stops every node: children get
SIGINT, are waited for, and are killed only if they do not exit in time; a child also gets
SIGTERM from the kernel if this launcher dies without cleaning up (PR_SET_PDEATHSIG).
"""
from __future__ import annotations

import argparse
import ctypes
import importlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

NODES = {  # executable name -> (module, node class)
    "clock": ("magbrake_sim.nodes.clock", "ClockNode"),
    "supply_circuit": ("magbrake_sim.nodes.supply_circuit", "SupplyCircuitNode"),
    "em_solver": ("magbrake_sim.nodes.em_solver", "EmSolverNode"),
    "pad_dynamics": ("magbrake_sim.nodes.pad_dynamics", "PadDynamicsNode"),
    "rig_sensors": ("magbrake_sim.nodes.rig_sensors", "RigSensorsNode"),
    "test_sequence": ("magbrake_sim.nodes.test_sequence", "TestSequenceNode"),
}
REALTIME_RIG = ("realtime_rig", "magbrake_sim.nodes.realtime_rig", "RealtimeRigNode")
LAYOUTS = ("single", "graph")
STOP_TIMEOUT_S = 10.0  # a child that has not exited this long after SIGINT is killed
RECORDER_TIMEOUT_S = 30.0  # at the end, wait this long for the recorder's last ticks
CHILD_POLL_S = 0.2  # how often the launcher checks its node processes (not after every callback)
_PR_SET_PDEATHSIG = 1

__all__ = ["main", "build_parser", "run", "default_params_file", "process_group", "NODES"]


def default_params_file() -> Path:
    """config/rig.params.yaml of the source tree or of the installed share/ directory."""
    here = Path(__file__).resolve()
    candidates = [here.parents[3] / "config" / "rig.params.yaml",
                  Path(sys.prefix) / "share" / "magbrake_sim" / "config" / "rig.params.yaml"]
    found = next((c for c in candidates if c.exists()), None)
    if found is not None:
        return found
    try:  # a colcon install: <prefix>/share/magbrake_sim found through the ament index
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory("magbrake_sim")) / "config" / "rig.params.yaml"
    except (ImportError, LookupError, ValueError, OSError):
        return candidates[0]


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="rig", description=__doc__.split("\n\n")[0])
    p.add_argument("--params", default=None, help="ROS parameter file (default: "
                   "config/rig.params.yaml)")
    p.add_argument("--config", default=None, help="rig configuration YAML (overrides "
                   "config_file of the parameter file)")
    p.add_argument("--one-process", action="store_true", help="all nodes in this process")
    p.add_argument("--mode", choices=["lockstep", "realtime"], default=None,
                   help="lockstep: every tick as fast as the graph computes it, deterministic "
                   "(default); realtime: ticks paced to wall-clock time / rate factor, for "
                   "hardware in the loop")
    p.add_argument("--layout", choices=LAYOUTS, default=None,
                   help="real time: single (default: one node steps the coupled rig; 1 kHz "
                   "with bounded latency) or graph (one node per sub-model, as in lockstep); "
                   "lockstep: graph only")
    p.add_argument("--rate-factor", type=float, default=None,
                   help="real time: simulated seconds per wall-clock second [1]")
    p.add_argument("--realtime-priority", type=int, default=None,
                   help="single layout: SCHED_FIFO priority of the rig process (1-99, 0 = "
                   "normal scheduling; default from the parameter file)")
    p.add_argument("--dt", type=float, default=None, help="tick length [s]")
    p.add_argument("--duration", type=float, default=None, help="simulation end time [s]")
    p.add_argument("--lookahead", type=int, default=None, help="ticks the clock keeps open "
                   "ahead of the acknowledged ones (1 = one tick at a time; in real time none "
                   "opens before its wall-clock time)")
    p.add_argument("--keep-running", action="store_true", help="do not stop when the test "
                   "sequence has finished: run to --duration (the clock's stop_when_finished "
                   "off)")
    p.add_argument("--model", default=None, help="electromagnetic model")
    p.add_argument("--no-sequence", action="store_true",
                   help="no test sequence: an external controller commands the rig")
    p.add_argument("--without", action="append", default=[], choices=sorted(NODES),
                   help="do not start this node (e.g. run it on another host)")
    p.add_argument("--out", default=None, help="record and write timeseries.csv, "
                   "summary.json, plot.png here when the clock finishes")
    p.add_argument("--no-plot", action="store_true", help="with --out: no plot.png")
    p.add_argument("--quiet", action="store_true", help="children's logs at warning level")
    p.add_argument("--executor", choices=["events", "default"], default=None,
                   help="rclpy executor of every node: events (default; rclpy's events "
                   "executor) or default (SingleThreadedExecutor; for comparison)")
    return p


def layout_of(args: argparse.Namespace) -> str:
    """The layout a command line asks for (see the module docstring)."""
    realtime = args.mode == "realtime"
    layout = args.layout or ("single" if realtime else "graph")
    if layout == "single" and not realtime:
        raise SystemExit("rig: --layout single runs in real time only (add --mode realtime)")
    return layout


def _overrides(args: argparse.Namespace, participants: list[str]) -> dict[str, dict[str, Any]]:
    """Per-node parameter overrides from the command line. They go into a second parameter
    file: a node's own section of the first file would win over ``-p`` (a wildcard)."""
    nodes: dict[str, dict[str, Any]] = {"clock": {"participants": participants}}
    if args.config:
        for name in [*NODES, REALTIME_RIG[0], "current_controller"]:
            nodes.setdefault(name, {})["config_file"] = str(Path(args.config).resolve())
    realtime_rig = nodes.setdefault(REALTIME_RIG[0], {})
    for key, value in (("mode", args.mode), ("rate_factor", args.rate_factor),
                       ("dt_s", args.dt), ("end_time_s", args.duration)):
        if value is not None:
            nodes["clock"][key] = float(value) if key != "mode" else value
            if key != "mode":
                realtime_rig[key] = float(value)
    # The single layout runs the test sequence in process unless an external controller
    # commands the rig; without --duration it runs to the sequence's end, or for ever.
    realtime_rig["sequence"] = not args.no_sequence
    if args.duration is None:
        realtime_rig["end_time_s"] = -1.0 if args.no_sequence else 0.0
    if args.realtime_priority is not None:
        realtime_rig["realtime_priority"] = int(args.realtime_priority)
    if args.out:  # the recorder needs tick 0 and the magnetic state of every tick
        realtime_rig["magnetic_state_rate_hz"] = 1e6
        realtime_rig["start_after_subscribers"] = ["recorder"]
        nodes["clock"]["start_after_subscribers"] = ["recorder"]
    if args.lookahead is not None:
        nodes["clock"]["lookahead_ticks"] = int(args.lookahead)
    if args.keep_running:
        nodes["clock"]["stop_when_finished"] = False
        realtime_rig["stop_when_finished"] = False
    if args.model:
        nodes.setdefault("em_solver", {})["model"] = args.model
        realtime_rig["model"] = args.model
    if args.no_sequence:
        for name in ("supply_circuit", "pad_dynamics"):
            nodes.setdefault(name, {})["command_mode"] = "latest"
        nodes.setdefault("test_sequence", {})["enabled"] = False
        # An external controller is not part of the exchange: in lockstep, tick by tick, so
        # that the graph does not run ahead of the commands it is sent. In real time no tick
        # opens before its wall-clock time, so the window only lets a late graph catch up.
        if args.mode != "realtime":
            nodes["clock"].setdefault("lookahead_ticks", 1)
    return nodes


def _ros_args(args: argparse.Namespace, participants: list[str], tmpdir: str) -> list[str]:
    import yaml

    params = args.params or str(default_params_file())
    overrides = Path(tmpdir) / "overrides.params.yaml"
    overrides.write_text(yaml.safe_dump({name: {"ros__parameters": values} for name, values in
                                         _overrides(args, participants).items()}))
    ros = ["--ros-args", "--params-file", params, "--params-file", str(overrides)]
    if args.quiet:
        ros += ["--log-level", "warn"]
    return ros


def process_group(pgid: int) -> list[tuple[int, str, float]]:
    """(pid, state letter, user + system CPU time [s]) of every process in process group
    ``pgid``, from /proc (Linux): what tests check is gone, what benchmarks charge to a graph."""
    ticks_per_s = os.sysconf("SC_CLK_TCK")
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid:
                found.append((int(entry.name), fields[0],
                              (int(fields[11]) + int(fields[12])) / ticks_per_s))
    return found


def _die_with_parent() -> None:
    """preexec_fn: SIGTERM to the child if the launcher dies (Linux)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


def _stop(children: list[subprocess.Popen]) -> None:
    """SIGINT every child still running, wait, then kill the stragglers."""
    for child in children:
        if child.poll() is None:
            try:
                child.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for child in children:
        try:
            child.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


EXIT_INTERRUPTED = 130  # stopped by Ctrl-C / SIGTERM before the run finished
EXIT_FAULT = 2  # the clock (or the real-time rig) faulted: the supply was left de-energised
EXIT_NODE_DIED = 1  # a node process exited on its own


def run(args: argparse.Namespace) -> int:
    """Start the rig; returns when it finished (0), faulted (2), a node died (1) or on
    Ctrl-C / SIGTERM (130)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    from .clock import DEFAULT_PARTICIPANTS
    from .common import (
        EXECUTOR_ENV,
        SHUTDOWN,
        freeze_heap,
        init_without_signal_handlers,
        make_executor,
        single_thread_blas,
    )

    layout = layout_of(args)
    if layout == "single":
        if args.without:
            raise SystemExit("rig: --without applies to the graph layout (--layout graph)")
        programs = {REALTIME_RIG[0]: REALTIME_RIG[1:]}
    else:
        programs = {n: NODES[n] for n in NODES if n not in args.without}
    participants = list(DEFAULT_PARTICIPANTS)  # a node run elsewhere (--without) still takes part
    tmpdir = tempfile.mkdtemp(prefix="magbrake_rig-")
    ros = _ros_args(args, participants, tmpdir)
    children: dict[str, subprocess.Popen] = {}
    nodes: list[Any] = []
    try:
        with init_without_signal_handlers(["magbrake_rig", *ros]):
            try:
                single_thread_blas()  # the launcher (and every node with --one-process)
                executor = make_executor(args.executor)
                if args.one_process:
                    for module, cls in programs.values():
                        nodes.append(getattr(importlib.import_module(module), cls)())
                else:
                    env = dict(os.environ)
                    if args.executor:
                        env[EXECUTOR_ENV] = args.executor
                    for name, (module, _) in programs.items():
                        children[name] = subprocess.Popen(
                            [sys.executable, "-m", module, *ros], env=env,
                            preexec_fn=_die_with_parent)
                watcher = _Watcher(args, ros)
                nodes.append(watcher.node)
                if watcher.recorder is not None:
                    nodes.append(watcher.recorder)
                for node in nodes:
                    executor.add_node(node)
                freeze_heap()
                next_poll = time.monotonic()
                while not watcher.finished and not watcher.fault and rclpy.ok() and \
                        not SHUTDOWN.requested:
                    executor.spin_once(timeout_sec=CHILD_POLL_S)
                    if SHUTDOWN.requested:
                        break  # Ctrl-C reached the children too: their exits are expected
                    # The recorder's callbacks come several per tick: a wait on the children
                    # after each would cost the graph a share of a core.
                    if time.monotonic() < next_poll:
                        continue
                    next_poll = time.monotonic() + CHILD_POLL_S
                    dead = [(name, c.returncode) for name, c in children.items()
                            if c.poll() is not None]
                    if dead:
                        print("rig: " + ", ".join(f"node {name} exited (code {code})"
                                                  for name, code in dead) + ": stopping",
                              file=sys.stderr)
                        return EXIT_NODE_DIED
                if SHUTDOWN.requested or not rclpy.ok():
                    print("rig: interrupted: stopping every node", file=sys.stderr)
                    return EXIT_INTERRUPTED
                if watcher.fault:
                    print(f"rig: fault: {watcher.fault}; the supply is de-energised",
                          file=sys.stderr)
                    return EXIT_FAULT
                watcher.wait_for_recorder(executor)
                watcher.write()
                return 0
            finally:
                for node in nodes:  # before the context goes: nothing publishes after it
                    close = getattr(node, "close", None)
                    if close is not None:
                        close("stopped by the launcher")
                    node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    finally:
        _stop(list(children.values()))
        shutil.rmtree(tmpdir, ignore_errors=True)


class _Watcher:
    """Follows the clock's latched status; owns the recorder when recording."""

    def __init__(self, args: argparse.Namespace, ros: list[str]) -> None:
        from rclpy.node import Node

        from magbrake_msgs.msg import ClockStatus

        from ..config import load_config
        from .qos import qos_of
        from .recorder import RecorderNode
        from .topics import CLOCK_STATUS

        self.args = args
        self.finished = False
        self.clock_status: Any = None
        self.node = Node("rig_launcher")
        self._finished_state = ClockStatus.STATE_FINISHED
        self._fault_state = getattr(ClockStatus, "STATE_FAULT", 4)
        self.fault = ""
        self.node.create_subscription(ClockStatus, CLOCK_STATUS.name, self._on_status,
                                      qos_of(CLOCK_STATUS))
        self.recorder = None
        if args.out:
            cfg = load_config(args.config) if args.config else load_config(self._config_file())
            method = f"ros-{args.mode or 'lockstep'}" + ("-one-process" if args.one_process
                                                         else "")
            single = layout_of(args) == "single"
            if single:
                method = "ros-realtime-single" + ("-one-process" if args.one_process else "")
            # The single layout's test sequence runs inside the rig: no command topics.
            self.recorder = RecorderNode(
                cfg, commands_from_sequence=not args.no_sequence and not single, method=method)

    def _config_file(self) -> str | None:
        import yaml
        path = self.args.params or str(default_params_file())
        data = yaml.safe_load(Path(path).read_text()) or {}
        for section in data.values():
            value = (section or {}).get("ros__parameters", {}).get("config_file")
            if value:
                resolved = Path(value)
                return str(resolved if resolved.is_absolute() else Path(path).parent / resolved)
        return None

    def _on_status(self, msg: Any) -> None:
        self.clock_status = msg
        if msg.state == self._finished_state:
            self.finished = True
        elif msg.state == self._fault_state:
            self.fault = getattr(msg, "fault", "") or "the clock reported a fault"

    def wait_for_recorder(self, executor: Any) -> None:
        """Spin until the recorder has every tick up to the clock's final one, or say how many
        are missing after RECORDER_TIMEOUT_S (they are then absent from the files, not
        invented)."""
        if self.recorder is None or self.clock_status is None:
            return
        final = int(self.clock_status.tick)
        deadline = time.monotonic() + RECORDER_TIMEOUT_S
        while self.recorder.missing(final) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        missing = self.recorder.missing(final)
        if missing:
            print(f"rig: the recorder is missing the last {missing} ticks (up to {final}); "
                  f"the files end at tick {self.recorder.last_tick}", file=sys.stderr)

    def write(self) -> None:
        if self.recorder is not None and self.args.out:
            c = self.clock_status
            clock = {"mode": "realtime" if c.mode == c.MODE_REALTIME else "lockstep",
                     "rate_factor": c.rate_factor, "achieved_rate_factor": c.achieved_rate_factor,
                     "overruns": c.overruns, "ticks": c.tick + 1}
            if c.mode == c.MODE_REALTIME:
                clock.update(latency_p50_s=c.latency_p50_s, latency_p99_s=c.latency_p99_s)
            paths = self.recorder.write(self.args.out, plot=not self.args.no_plot,
                                        final_tick=c.tick, extra={"clock": clock})
            s = self.recorder.summary(c.tick)
            print(f"rig: {s['ticks']} ticks, {s['sim_time_s']:.3f} s simulated in "
                  f"{s['wall_time_s']:.1f} s; peak current {s['peak_current_A']:.4g} A; wrote "
                  f"{', '.join(paths.values())}")


def main(argv: Sequence[str] | None = None) -> None:
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(remove_ros_args(["rig", *argv])[1:])
    sys.exit(run(args))


if __name__ == "__main__":
    main()
