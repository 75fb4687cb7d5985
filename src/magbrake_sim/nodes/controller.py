"""``current_controller``: an example external controller (what a real rig controller does over
DDS): a PI controller that holds the ammeter current at a set-point by commanding the supply
voltage, reading only the instrument readings. Run it with the rig's test sequence switched
off (``rig --no-sequence``); it is not a lockstep participant, so it works in real-time mode
(and in lockstep mode, acting on whatever reading arrived last).

The control law is plain: V = V_ff + k_p e + k_i ∫e dt with e = I_set - I_meas, the integral
frozen while the output saturates (anti-windup), V_ff = I_set * feedforward_resistance_ohm.
"""
from __future__ import annotations

from typing import Any

from rclpy.node import Node

from magbrake_msgs.msg import InstrumentReadings, SupplyCommand

from .common import DiagnosticsReporter, ParamSpec, declare, spin_node, time_ns_of, use_sim_time
from .qos import qos_of
from .topics import INSTRUMENT_READINGS, SUPPLY_COMMAND

__all__ = ["CurrentController", "PiController", "main"]

PARAMS = [
    ParamSpec("setpoint_a", 40.0, "ammeter current set-point [A]", 0.0, 1e4),
    ParamSpec("kp_v_per_a", 0.2, "proportional gain [V/A]", 0.0, 1e3),
    ParamSpec("ki_v_per_a_s", 20.0, "integral gain [V/(A s)]", 0.0, 1e6),
    ParamSpec("feedforward_resistance_ohm", 0.575, "feed-forward V = I_set R (steady-state "
              "resistance seen by the supply) [ohm]", 0.0, 1e4),
    ParamSpec("min_voltage_v", 0.0, "lowest voltage command [V]", -1e4, 1e4),
    ParamSpec("max_voltage_v", 48.0, "highest voltage command [V]", -1e4, 1e4),
]


class PiController:
    """Discrete PI with conditional integration (no rclpy)."""

    def __init__(self, kp: float, ki: float, lower: float, upper: float) -> None:
        self.kp, self.ki, self.lower, self.upper = kp, ki, lower, upper
        self.integral = 0.0

    def update(self, error: float, feedforward: float, dt_s: float) -> float:
        candidate = self.integral + error * dt_s
        output = feedforward + self.kp * error + self.ki * candidate
        if self.lower <= output <= self.upper:
            self.integral = candidate  # integrate only while not saturated (anti-windup)
        output = feedforward + self.kp * error + self.ki * self.integral
        return min(max(output, self.lower), self.upper)


class CurrentController(Node):
    """Ammeter-current PI controller over the instrument readings."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("current_controller", **kwargs)
        use_sim_time(self)
        self.p = declare(self, PARAMS, lambda v: "min_voltage_v must not exceed max_voltage_v"
                         if v["min_voltage_v"] > v["max_voltage_v"] else None)
        self.pi = PiController(self.p["kp_v_per_a"], self.p["ki_v_per_a_s"],
                               self.p["min_voltage_v"], self.p["max_voltage_v"])
        self.last_ns: int | None = None
        self.last_error_a = 0.0
        self.pub = self.create_publisher(SupplyCommand, SUPPLY_COMMAND.name,
                                         qos_of(SUPPLY_COMMAND))
        self.create_subscription(InstrumentReadings, INSTRUMENT_READINGS.name, self._on_reading,
                                 qos_of(INSTRUMENT_READINGS))
        self.diagnostics = DiagnosticsReporter(self, "magbrake example controller", lambda: (
            0, "tracking", {"setpoint_a": f"{self.p['setpoint_a']:g}",
                            "error_a": f"{self.last_error_a:.4g}"}))

    def _on_reading(self, msg: InstrumentReadings) -> None:
        t_ns = time_ns_of(msg.header.stamp)
        if self.last_ns is not None and t_ns <= self.last_ns:
            return  # repeated or reordered sample
        dt_s = 0.0 if self.last_ns is None else (t_ns - self.last_ns) * 1e-9
        self.last_ns = t_ns
        setpoint = self.p["setpoint_a"]
        self.last_error_a = setpoint - msg.ammeter_current_a
        voltage = self.pi.update(self.last_error_a,
                                 setpoint * self.p["feedforward_resistance_ohm"], dt_s)
        cmd = SupplyCommand(supply_voltage_v=voltage)
        cmd.header.stamp = msg.header.stamp  # the sample it reacts to (sim time)
        self.pub.publish(cmd)


def main(args: list[str] | None = None) -> None:
    spin_node(CurrentController, args)


if __name__ == "__main__":
    main()
