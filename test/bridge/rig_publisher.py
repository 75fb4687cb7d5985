"""Test helper (run as a process): publishes COUNT InstrumentReadings at RATE Hz with the
rig's QoS, plus one supply command per 10 readings, once RECORDERS subscribers matched.
Prints 'published <topic> <n>' lines, then 'done'."""
from __future__ import annotations

import argparse
import sys
import time

import rclpy
from rclpy.duration import Duration

from magbrake_msgs.msg import InstrumentReadings, SupplyCommand
from magbrake_sim.nodes import topics
from magbrake_sim.nodes.qos import profile


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--rate", type=float, default=1000.0)  # [Hz]
    p.add_argument("--pads", type=int, default=10)
    p.add_argument("--match-timeout", type=float, default=20.0)  # [s]
    args = p.parse_args()
    rclpy.init()
    node = rclpy.create_node("rig_publisher")
    pub = node.create_publisher(InstrumentReadings, topics.INSTRUMENT_READINGS.name,
                                profile(topics.INSTRUMENT_READINGS.qos))
    cmd = node.create_publisher(SupplyCommand, topics.SUPPLY_COMMAND.name,
                                profile(topics.SUPPLY_COMMAND.qos))
    deadline = time.monotonic() + args.match_timeout
    while pub.get_subscription_count() < 1 or cmd.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            print("no subscriber matched", flush=True)
            return 3
        rclpy.spin_once(node, timeout_sec=0.05)
    msg = InstrumentReadings()
    msg.header.frame_id = "rail"
    msg.load_cell_force_n = [0.0] * args.pads
    msg.displacement_m = [0.0] * args.pads
    period_ns = int(1e9 / args.rate)
    t0 = time.monotonic_ns()
    n_cmd = 0
    for k in range(args.count):
        while time.monotonic_ns() < t0 + k * period_ns:
            pass  # busy wait: the rig's full rate is 1 kHz, sleep granularity is too coarse
        msg.sequence = k
        msg.ammeter_current_a = float(k)
        pub.publish(msg)
        if k % 10 == 0:
            c = SupplyCommand()
            c.supply_voltage_v = 24.0
            cmd.publish(c)
            n_cmd += 1
    cmd.wait_for_all_acked(Duration(seconds=5))
    print(f"published {topics.INSTRUMENT_READINGS.name} {args.count}", flush=True)
    print(f"published {topics.SUPPLY_COMMAND.name} {n_cmd}", flush=True)
    print("done", flush=True)
    time.sleep(0.5)  # let the best-effort tail arrive before the publisher disappears
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
