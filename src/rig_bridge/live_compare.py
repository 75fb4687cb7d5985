"""Live comparison node: the same comparison as ``magbrake validate``, on the graph.

The player replays a recording, its readings remapped away from the rig's topic, its
commands into the emulated rig graph::

    magbrake bag play BAG --remap /magbrake/instruments/readings:=/magbrake/recorded/readings
    magbrake validate --live --out out/live --label magnetic_circuit

This node subscribes to the recorded readings (``--measured-topic``) and to the emulated rig's
readings (``--simulated-topic``), keeps them (callbacks only append), prints the running
ammeter RMSE, and on SIGINT / ``--duration`` writes metrics.json, report.md and plots.
Each stream's time is taken relative to its own first header stamp (the rig's graph runs on
its own simulation clock), shifted by ``--offset`` [s] for the simulated one.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from magbrake_msgs.msg import InstrumentReadings

from .errors import ValidationError
from .topics import INSTRUMENTS
from .validation.recording import TIME_BASE_STAMPS, Recording
from .validation.run import base_metrics, compare, write_outputs

__all__ = ["LiveComparison", "run", "MEASURED_TOPIC"]

MEASURED_TOPIC = "/magbrake/recorded/readings"
REPORT_PERIOD_S = 1.0  # [s] running figures on the console
QUEUE_DEPTH = 10_000  # [messages] best effort: matches sensor-data publishers


def _arrays(rows: list[tuple]) -> dict[str, np.ndarray]:
    stamps = np.array([r[0] for r in rows], dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    return {"t_s": (stamps[order] - stamps[order][0]) * 1e-9,
            "ammeter_current_A": np.array([r[1] for r in rows])[order],
            "supply_voltage_V": np.array([r[2] for r in rows])[order],
            "load_cell_N": np.array([r[3] for r in rows], dtype=float)[order],
            "gap_m": np.array([r[4] for r in rows], dtype=float)[order]}


def _row(m: InstrumentReadings) -> tuple:
    return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.ammeter_current_a,
            m.supply_voltage_v, list(m.load_cell_force_n), list(m.displacement_m))


class LiveComparison(Node):
    def __init__(self, *, measured_topic: str = MEASURED_TOPIC,
                 simulated_topic: str = INSTRUMENTS.name, offset_s: float = 0.0,
                 node_name: str = "magbrake_live_comparison") -> None:
        super().__init__(node_name)
        self.measured: list[tuple] = []
        self.simulated: list[tuple] = []
        self.offset_s = offset_s
        self.topics = (measured_topic, simulated_topic)
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(InstrumentReadings, measured_topic,
                                 lambda m: self.measured.append(_row(m)), qos)
        self.create_subscription(InstrumentReadings, simulated_topic,
                                 lambda m: self.simulated.append(_row(m)), qos)
        self.create_timer(REPORT_PERIOD_S, self._report)

    def recording(self) -> Recording:
        if len(self.measured) < 2:
            raise ValidationError(f"{self.topics[0]}: fewer than 2 readings received; is the "
                                  "player running (with the readings remapped there)?")
        a = _arrays(self.measured)
        return Recording(path=Path(self.topics[0].strip("/").replace("/", "_")), t0_ns=0,
                         t_s=a["t_s"], ammeter_current_A=a["ammeter_current_A"],
                         supply_voltage_V=a["supply_voltage_V"], load_cell_N=a["load_cell_N"],
                         gap_m=a["gap_m"], custom_data={"live": "true"},
                         time_base=TIME_BASE_STAMPS)

    def simulated_series(self) -> dict[str, np.ndarray]:
        if len(self.simulated) < 2:
            raise ValidationError(f"{self.topics[1]}: fewer than 2 readings received; is the "
                                  "emulated rig running?")
        a = _arrays(self.simulated)
        sim = {"t_s": a["t_s"] + self.offset_s, "ammeter_current_A": a["ammeter_current_A"],
               "supply_voltage_V": a["supply_voltage_V"]}
        for k in range(a["load_cell_N"].shape[1]):
            sim[f"pad{k + 1}_load_cell_N"] = a["load_cell_N"][:, k]
            sim[f"pad{k + 1}_gap_m"] = a["gap_m"][:, k]
        return sim

    def _report(self) -> None:
        text = f"measured {len(self.measured)}, simulated {len(self.simulated)}"
        if len(self.measured) > 1 and len(self.simulated) > 1:
            rec, sim = self.recording(), self.simulated_series()
            ok = rec.t_s <= sim["t_s"][-1]
            err = (np.interp(rec.t_s[ok], sim["t_s"], sim["ammeter_current_A"])
                   - rec.ammeter_current_A[ok])
            text += f", ammeter RMSE so far {np.sqrt(np.mean(err**2)):.4g} A"
        print(f"[live] {text}", file=sys.stderr, flush=True)

    def write(self, out: Path, label: str, *, plots: bool = True,
              detachment_gap_m: float | None = None) -> dict:
        """``detachment_gap_m`` [m]: default the default configuration's."""
        if detachment_gap_m is None:
            from magbrake_sim.config import load_config

            detachment_gap_m = load_config(None).sequence.detachment_gap_m
        rec = self.recording()
        metrics, detachments = base_metrics(rec, source=f"live: {self.topics[0]}", drive="live",
                                            detachment_gap_m=detachment_gap_m)
        sim = self.simulated_series()
        if rec.pads != len([c for c in sim if c.endswith("_gap_m")]):
            raise ValidationError(f"{self.topics[0]} has {rec.pads} pads, {self.topics[1]} has "
                                  f"{len([c for c in sim if c.endswith('_gap_m')])}.")
        result = compare(rec, sim, detachments)
        series = {label: result.pop("resampled")}
        metrics["models"][label] = {"status": "ok", "simulated_topic": self.topics[1], **result}
        write_outputs(out, rec, metrics, series, detachments, plots=plots)
        return metrics


def run(args: argparse.Namespace, ros_args: Sequence[str] | None = None) -> int:
    if args.out.exists():
        from .errors import BagExistsError

        raise BagExistsError(f"{args.out} exists already, not overwriting.")
    rclpy.init(args=list(ros_args) if ros_args is not None else None)
    node = None
    try:
        node = LiveComparison(measured_topic=args.measured_topic,
                              simulated_topic=args.simulated_topic, offset_s=args.offset)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while rclpy.ok() and (deadline is None or time.monotonic() < deadline):
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    assert node is not None
    from magbrake_sim.config import load_config

    gap_m = load_config(str(args.config) if args.config else None).sequence.detachment_gap_m
    metrics = node.write(args.out, args.label, plots=not args.no_plots, detachment_gap_m=gap_m)
    cur = metrics["models"][args.label]["channels"]["ammeter_current"]
    print(f"{args.label} (live): ammeter current RMSE {cur['rmse']:.4g} A; wrote {args.out}")
    node.destroy_node()
    return 0
