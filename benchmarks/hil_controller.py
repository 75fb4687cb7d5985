"""A brake controller as a rig user writes one: plain rclpy and the rig's message types, no
magbrake code. A PI loop on the ammeter current commands the supply voltage on every reading
(1 kHz), stamping each command with the stamp of the reading it reacts to (the README's stamp
rule), and measures what it sees:

- command-to-reading latency: from publishing a command to receiving the first circuit state
  whose ``command_stamp`` shows that command in force;
- reading latency: from a reading's due time on the rig's schedule (the anchor the rig reports
  on /diagnostics; CLOCK_MONOTONIC is one clock for every process of the machine) to its arrival;
- readings per wall-clock second, and the rig's own overruns and ticks (from /diagnostics).

Run: ``python benchmarks/hil_controller.py --duration 20 --out stats.json`` beside
``magbrake rig --mode realtime --no-sequence``; it writes its figures as JSON and exits.
"""
from __future__ import annotations

import argparse
import json
import signal
import time
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from magbrake_msgs.msg import CircuitState, InstrumentReadings, SupplyCommand

SETPOINT_A = 40.0  # ammeter current set-point [A]
KP_V_PER_A, KI_V_PER_A_S = 0.2, 20.0
FEEDFORWARD_OHM = 0.575  # 10 pads of 4.5 ohm in parallel + the 0.125 ohm ammeter
V_MIN, V_MAX = 0.0, 48.0


def percentiles_ms(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50_ms": None, "p99_ms": None, "max_ms": None, "count": 0}
    a = 1e3 * np.asarray(values)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()), "count": int(a.size)}


class Controller(Node):
    def __init__(self) -> None:
        super().__init__("hil_bench_controller")
        self.integral = 0.0
        self.last_stamp_ns: int | None = None
        self.sent: dict[int, float] = {}  # command stamp -> wall time sent
        self.pending: list[int] = []  # stamps of commands not yet seen in force, in order
        self.command_latency: list[float] = []
        self.reading_latency: list[float] = []
        self.readings = 0
        self.first_reading_wall: float | None = None
        self.last_reading_wall = 0.0
        self.anchor: tuple[float, int, float] | None = None  # wall, tick, dt / rate
        self.rig_values: dict[str, str] = {}
        self.rig_level = 0
        self.pub = self.create_publisher(SupplyCommand, "/magbrake/command/supply_voltage", 10)
        sensor = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(InstrumentReadings, "/magbrake/instruments/readings",
                                 self.on_reading, sensor)
        self.create_subscription(CircuitState, "/magbrake/circuit/state", self.on_circuit,
                                 QoSProfile(depth=100))
        self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)

    def on_reading(self, msg: InstrumentReadings) -> None:
        now = time.monotonic()
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            return
        dt_s = 0.0 if self.last_stamp_ns is None else (stamp_ns - self.last_stamp_ns) * 1e-9
        self.last_stamp_ns = stamp_ns
        self.readings += 1
        if self.first_reading_wall is None:
            self.first_reading_wall = now
        self.last_reading_wall = now
        if self.anchor is not None:
            anchor_wall, anchor_tick, period = self.anchor
            tick = round(stamp_ns * 1e-9 / period) if period else 0
            self.reading_latency.append(now - (anchor_wall + (tick - anchor_tick) * period))
        error = SETPOINT_A - msg.ammeter_current_a
        candidate = self.integral + error * dt_s
        out = SETPOINT_A * FEEDFORWARD_OHM + KP_V_PER_A * error + KI_V_PER_A_S * candidate
        if V_MIN <= out <= V_MAX:
            self.integral = candidate
        out = min(max(SETPOINT_A * FEEDFORWARD_OHM + KP_V_PER_A * error +
                      KI_V_PER_A_S * self.integral, V_MIN), V_MAX)
        cmd = SupplyCommand(supply_voltage_v=out)
        cmd.header.stamp = msg.header.stamp
        self.pub.publish(cmd)
        self.sent[stamp_ns] = time.monotonic()
        self.pending.append(stamp_ns)

    def on_circuit(self, msg: CircuitState) -> None:
        now = time.monotonic()
        applied = msg.command_stamp.sec * 1_000_000_000 + msg.command_stamp.nanosec
        while self.pending and self.pending[0] <= applied:
            stamp = self.pending.pop(0)
            if stamp == applied:
                self.command_latency.append(now - self.sent.pop(stamp))
            else:
                self.sent.pop(stamp, None)  # superseded before it took effect

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(("/realtime_rig", "/clock")):
                self.rig_values = {kv.key: kv.value for kv in status.values}
                self.rig_level = status.level[0] if isinstance(status.level, bytes) else \
                    int(status.level)
                v = self.rig_values
                if "schedule_anchor_monotonic_s" in v:
                    period = float(v.get("dt_s", "0.001")) / float(v.get("rate_factor", "1"))
                    self.anchor = (float(v["schedule_anchor_monotonic_s"]),
                                   int(v["schedule_anchor_tick"]), period)

    def stats(self) -> dict[str, Any]:
        wall = (self.last_reading_wall - self.first_reading_wall) if self.first_reading_wall \
            else 0.0
        v = self.rig_values
        return {"readings": self.readings,
                "readings_per_s": (self.readings - 1) / wall if wall > 0 else 0.0,
                "command_to_reading": percentiles_ms(self.command_latency),
                "reading_latency": percentiles_ms(self.reading_latency),
                "rig_overruns": int(v["overruns"]) if "overruns" in v else None,
                "rig_ticks": int(v["tick"]) if "tick" in v else None,
                "rig_achieved_rate_factor": float(v["achieved_rate_factor"])
                if "achieved_rate_factor" in v else None,
                "rig_level": self.rig_level,
                "rig_step_time_mean_ms": 1e3 * float(v["step_time_mean_s"])
                if "step_time_mean_s" in v else None,
                "rig_step_time_max_ms": 1e3 * float(v["step_time_max_s"])
                if "step_time_max_s" in v else None}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="wall time to run [s]")
    parser.add_argument("--settle", type=float, default=5.0,
                        help="wall time after the first reading before measuring [s]")
    parser.add_argument("--out", required=True, help="JSON file for the figures")
    args = parser.parse_args()
    stop = []
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    node = Controller()
    from rclpy.experimental import EventsExecutor  # rclpy's own; a third of the CPU per message
    executor = EventsExecutor()
    executor.add_node(node)
    deadline = None
    settled = False
    start = time.monotonic()
    while not stop:
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if node.first_reading_wall is not None and not settled and \
                now - node.first_reading_wall > args.settle:
            settled = True  # measure from here: discovery and start-up are not the loop
            node.command_latency.clear()
            node.reading_latency.clear()
            node.readings, node.first_reading_wall = 0, now
            ticks0 = node.rig_values.get("tick"), node.rig_values.get("overruns")
            deadline = now + args.duration
        if deadline is not None and now > deadline:
            break
        if deadline is None and now - start > 120:
            break  # no rig answered
    stats = node.stats()
    if settled and ticks0[0] is not None and stats["rig_ticks"] is not None:
        assert ticks0[1] is not None  # the rig reports its tick and overruns together
        stats["rig_ticks_measured"] = stats["rig_ticks"] - int(ticks0[0])
        stats["rig_overruns_measured"] = stats["rig_overruns"] - int(ticks0[1])
    with open(args.out, "w") as f:
        json.dump(stats, f, indent=1)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
