"""Benchmarks of rig_bridge (not tests; wall-clock figures of this machine).

    .venv/bin/python benchmarks/bench_bridge.py [--quick] [--out benchmarks/results_bridge.md]

1. Recorder throughput without loss: a publisher process sends messages at a paced rate for
   a few seconds; the recorder process (magbrake_recorder) records them; "lossless" when the
   bag holds every message published. Per executor and publisher QoS, up to the first rate
   with loss. The rig's need: 10 pads x 3 instruments x 1 kHz = 30 000 samples/s; the rig
   publishes them as 1 000 InstrumentReadings messages/s (all pads in one message), so the
   message rate needed is 1 kHz, or 30 kHz if every sample were a message of its own.
2. Player timing at rate 1.0: a 1 kHz bag is played into a subscriber in this process;
   inter-message interval error = received interval - recorded interval, p50 and p99 of |e|.
3. Validation run time on the reference bag, per model.
4. Bag tools on a 1,000,000-message bag (``--only bag-tools``, ``--messages N``): CPU time of
   ``magbrake bag info`` and ``magbrake bag play`` (as fast as it goes: ``--rate 10000``, no
   subscriber) as commands, of the bridge's reader alone, and of rosbags' AnyReader and the
   mcap library reading every message of the same file, side by side; CLI start-up
   (``magbrake --help``). CPU of a command = user + system time of its process.
Runs on an isolated ROS domain (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_BAG = ROOT / "config" / "reference_bag" / "detachment_synthetic"
TOPIC = "/magbrake/bench/samples"
READINGS = "/magbrake/instruments/readings"


# -- publisher process ----------------------------------------------------------------------
def publish(rate_hz: float, duration_s: float, kind: str, qos_name: str) -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    if qos_name == "sensor":  # the rig's SENSOR_DATA: best effort, keep last 10
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    else:  # reliable with a deep history, so the writer never overwrites an unacked sample
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                         reliability=ReliabilityPolicy.RELIABLE)
    if kind == "readings":
        from magbrake_msgs.msg import InstrumentReadings

        msg = InstrumentReadings()
        msg.load_cell_force_n = [0.0] * 10
        msg.displacement_m = [0.0] * 10
        pub = node.create_publisher(InstrumentReadings, READINGS, qos)
    else:
        from std_msgs.msg import Float64

        msg = Float64()
        pub = node.create_publisher(Float64, TOPIC, qos)
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            print("no subscriber", flush=True)
            return 3
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    count = int(rate_hz * duration_s)
    from rclpy.subscription import RCLError  # rclpy re-exports the pybind error there

    t0 = time.perf_counter()
    failed = 0
    for k in range(count):
        while (time.perf_counter() - t0) * rate_hz < k:  # pace; catch up after a stall
            pass
        try:
            pub.publish(msg)
        except RCLError:  # reliable history full for too long: the sample is not sent
            failed += 1
    achieved = count / (time.perf_counter() - t0)
    if qos_name == "reliable":
        pub.wait_for_all_acked(Duration(seconds=10))
    print(json.dumps({"published": count - failed, "publish_failed": failed,
                      "achieved_hz": achieved}), flush=True)
    time.sleep(1.0)  # best-effort tail
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# -- recorder throughput --------------------------------------------------------------------
def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    return env


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def recorder_trial(rate_hz: float, duration_s: float, kind: str, qos: str, executor: str,
                   domain: int, work: Path) -> dict:
    from rig_bridge.reader import open_bag

    out = work / f"rec_{kind}_{qos}_{executor}_{int(rate_hz)}"
    env = _env(domain)
    topic = READINGS if kind == "readings" else TOPIC
    rec = subprocess.Popen([sys.executable, "-m", "rig_bridge.recorder", "--out", str(out),
                            "--topics", topic, "--executor", executor], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    pub = subprocess.Popen([sys.executable, __file__, "_publish", "--rate", str(rate_hz),
                            "--duration", str(duration_s), "--kind", kind, "--qos", qos],
                           env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = pub.communicate(timeout=120)[0].strip().splitlines()[-1]
        result = json.loads(line)
    finally:
        _stop(pub)
        _stop(rec)
    with open_bag(out, allow_empty=True) as bag:
        recorded = bag.message_count
    return {"rate_hz": rate_hz, "kind": kind, "qos": qos, "executor": executor,
            "published": result["published"], "publish_failed": result["publish_failed"],
            "achieved_hz": result["achieved_hz"], "recorded": recorded,
            "lossless": recorded == result["published"] and result["publish_failed"] == 0}


# -- player timing --------------------------------------------------------------------------
def player_timing(domain: int, work: Path, rate_hz: float = 1000.0,
                  duration_s: float = 5.0) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import Float64

    from magbrake_sim.nodes.topics import SENSOR_DATA
    from rig_bridge.topics import bag_qos
    from rig_bridge.typestore import magbrake_typestore
    from rig_bridge.writer import BagWriter

    bag_path = work / f"play_{int(rate_hz)}"
    store = magbrake_typestore()
    period_ns = int(1e9 / rate_hz)
    with BagWriter(bag_path, typestore=store) as bag:
        bag.add_topic(TOPIC, "std_msgs/msg/Float64", qos=[bag_qos(SENSOR_DATA)])
        for k in range(int(rate_hz * duration_s)):
            bag.write_message(TOPIC, k * period_ns,
                              store.types["std_msgs/msg/Float64"](data=float(k)))
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_listener", context=ctx)
    from rclpy.experimental import EventsExecutor

    executor = EventsExecutor(context=ctx)  # lowest receive latency rclpy offers
    executor.add_node(node)
    recv: list[tuple[int, float]] = []
    node.create_subscription(Float64, TOPIC, lambda m: recv.append((time.monotonic_ns(), m.data)),
                             QoSProfile(depth=10000, reliability=ReliabilityPolicy.BEST_EFFORT))
    log = (work / "player.log").open("w")
    player = subprocess.Popen([sys.executable, "-m", "rig_bridge.player", str(bag_path),
                               "--wait-for-subscribers", "30", "--clock", "0"], env=_env(domain),
                              stdout=log, stderr=log, start_new_session=True)
    try:
        deadline = time.monotonic() + 60 + duration_s
        while player.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        _stop(player)
        executor.shutdown()
        node.destroy_node()
        ctx.try_shutdown()
    log.close()
    timing = [ln for ln in (work / "player.log").read_text().splitlines()
              if ln.startswith("timing:")]
    t_ns = np.array([r[0] for r in recv], dtype=np.int64)  # receive times
    seq = np.array([r[1] for r in recv])  # the messages' numbers
    consecutive = np.diff(seq) == 1
    err_us = (np.diff(t_ns)[consecutive] - period_ns) * 1e-3
    return {"rate_hz": rate_hz, "messages": int(rate_hz * duration_s), "received": len(recv),
            "interval_error_p50_us": float(np.percentile(np.abs(err_us), 50)),
            "interval_error_p99_us": float(np.percentile(np.abs(err_us), 99)),
            "interval_error_max_us": float(np.max(np.abs(err_us))),
            "total_drift_ms": float(((t_ns[-1] - t_ns[0]) - (seq[-1] - seq[0]) * period_ns)
                                    * 1e-6),
            "player_side": timing[-1] if timing else ""}


# -- validation run time --------------------------------------------------------------------
def validation_time(work: Path, models: list[str]) -> dict:
    from rig_bridge.validation import validate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t = time.perf_counter()
        metrics = validate(REFERENCE_BAG, models, work / "validation", plots=True)
        total = time.perf_counter() - t
    return {"total_s": total, "duration_s": metrics["duration_s"],
            "models": {m: {"status": r["status"], "wall_time_s": r.get("wall_time_s")}
                       for m, r in metrics["models"].items()}}


# -- bag tools: info, play, read -----------------------------------------------------------
BENCH_TOPICS = ("/bench/a", "/bench/b", "/bench/c")  # c reliable, a and b best effort


def write_million(path: Path, messages: int) -> Path:
    """``messages`` Float64 over three topics every 10 us, the bridge's MCAP writer."""
    from magbrake_sim.nodes.topics import RELIABLE_COMMAND, SENSOR_DATA
    from rig_bridge.topics import bag_qos
    from rig_bridge.typestore import magbrake_typestore
    from rig_bridge.writer import BagWriter

    store = magbrake_typestore()
    raw = store.serialize_cdr(store.types["std_msgs/msg/Float64"](data=1.0), "std_msgs/msg/Float64")
    with BagWriter(path, typestore=store) as bag:
        for topic in BENCH_TOPICS:
            qos = RELIABLE_COMMAND if topic.endswith("c") else SENSOR_DATA
            bag.add_topic(topic, "std_msgs/msg/Float64", qos=[bag_qos(qos)])
        for k in range(messages):
            bag.write(BENCH_TOPICS[k % 3], 1_000_000_000 + k * 10_000, raw)
    return path


def _child_cpu(args: list[str], env: dict[str, str] | None = None) -> tuple[float, float, str]:
    """(CPU [s], wall [s], stderr+stdout) of one child process."""
    t = time.perf_counter()
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    assert proc.stdout is not None  # stdout=PIPE
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"{args} exited {proc.returncode}: {out[-2000:]}")
    return usage.ru_utime + usage.ru_stime, wall, out


READERS = {  # name -> (imports, the read); only the read is timed
    "bridge": ("from rig_bridge.reader import open_bag", """
with open_bag(BAG, decode=False) as bag:
    n = sum(1 for _ in bag.messages())"""),
    "anyreader": ("from rosbags.highlevel import AnyReader", """
with AnyReader([BAG]) as r:
    n = sum(1 for _ in r.messages())"""),
    "mcap": ("from mcap.reader import make_reader", """
with open(next(BAG.glob("*.mcap")), "rb") as f:
    n = sum(1 for _ in make_reader(f).iter_messages(log_time_order=True))"""),
    "bridge_info": ("from rig_bridge.info import bag_info", """
n = bag_info(BAG).message_count"""),
}


def _read_cpu(name: str, bag: Path) -> dict:
    """CPU of one reader in a fresh process, around the read (imports timed apart)."""
    imports, read = READERS[name]
    code = ("import json, time, pathlib\nBAG = pathlib.Path(%r)\nt0 = time.process_time()\n"
            "%s\nt_import = time.process_time() - t0\nt0 = time.process_time()\n"
            "w0 = time.perf_counter()\n%s\nprint(json.dumps({'n': n, 'cpu_s': "
            "time.process_time() - t0, 'wall_s': time.perf_counter() - w0, "
            "'import_cpu_s': t_import}))") % (str(bag), imports, read)
    _, _, out = _child_cpu([sys.executable, "-c", code])
    return json.loads(out.strip().splitlines()[-1])


def bag_tools(work: Path, messages: int, domain: int) -> dict:
    bag = write_million(work / "million", messages)
    cli = [sys.executable, "-m", "magbrake_sim.cli"]
    res: dict = {"messages": messages}
    cpu, wall, _ = _child_cpu([*cli, "--help"])
    res["cli_help"] = {"cpu_s": cpu, "wall_s": wall}
    cpu, wall, out = _child_cpu([*cli, "bag", "info", str(bag)])
    res["info_command"] = {"cpu_s": cpu, "wall_s": wall}
    assert f"Messages:     {messages}" in out, out
    for name in READERS:
        res[name] = _read_cpu(name, bag)
        assert res[name]["n"] == messages, res[name]
    env = _env(domain)
    cpu, wall, out = _child_cpu([*cli, "bag", "play", str(bag), "--rate", "10000", "--clock",
                                 "0", "--quiet"], env=env)
    played = [ln for ln in out.splitlines() if ln.startswith("played ")]
    res["play_command"] = {"cpu_s": cpu, "wall_s": wall, "line": played[-1] if played else out}
    words = played[-1].replace(";", " ").replace(")", " ").split() if played else []
    if words:  # "played N messages in W s (R msg/s; CPU C s)": the playback alone
        n, wall_play, cpu_play = int(words[1]), float(words[4]), float(words[-2])
        res["play_command"].update(msg_per_s=n / wall_play, playback_cpu_s=cpu_play,
                                   msg_per_cpu_s=n / cpu_play)
        res["playback_cpu_over_anyreader_read"] = cpu_play / res["anyreader"]["cpu_s"]
    res["play_command_cpu_over_anyreader_read"] = cpu / res["anyreader"]["cpu_s"]
    return res


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "_publish":
        p = argparse.ArgumentParser()
        p.add_argument("_publish")
        p.add_argument("--rate", type=float)
        p.add_argument("--duration", type=float)
        p.add_argument("--kind")
        p.add_argument("--qos")
        a = p.parse_args()
        return publish(a.rate, a.duration, a.kind, a.qos)
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer rates, shorter trials")
    p.add_argument("--json", type=Path, default=None, help="also write the raw figures here")
    p.add_argument("--only", choices=["recorder", "player", "validation", "bag-tools"],
                   default=None)
    p.add_argument("--messages", type=int, default=1_000_000,
                   help="messages of the bag-tools bag (default 1,000,000)")
    args = p.parse_args()
    domain = 60 + os.getpid() % 40
    duration = 2.0 if args.quick else 3.0
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"Python {platform.python_version()}")
    results: dict = {"load_average_1min": os.getloadavg()[0], "machine": machine,
                     "recorder": [], "player": None, "validation": None}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        rates = [1000, 10000, 30000] if args.quick else [1000, 5000, 10000, 20000, 30000, 40000]
        for executor in ("events", "single") if args.only in (None, "recorder") else ():
            for qos in ("sensor", "reliable"):
                for rate in rates:
                    r = recorder_trial(rate, duration, "float64", qos, executor, domain, work)
                    results["recorder"].append(r)
                    print(json.dumps(r), flush=True)
                    if not r["lossless"]:
                        break
        if args.only in (None, "recorder"):
            r = recorder_trial(1000, duration, "readings", "sensor", "events", domain, work)
            results["recorder"].append(r)
            print(json.dumps(r), flush=True)
        if args.only in (None, "player"):
            results["player"] = player_timing(domain, work)
            print(json.dumps(results["player"]), flush=True)
        if args.only in (None, "bag-tools"):
            results["bag_tools"] = bag_tools(work, args.messages, domain)
            print(json.dumps(results["bag_tools"]), flush=True)
        if args.only in (None, "validation"):
            results["validation"] = validation_time(
                work, ["magnetic_circuit", "table", "lumped", "literature"])
            print(json.dumps(results["validation"]), flush=True)
    results["load_average_1min_end"] = os.getloadavg()[0]
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
