"""A minimal external brake controller for the emulated rig: copy it and change the control law.

It uses rclpy and the rig's message types (magbrake_msgs) only. On every instrument reading it
computes a supply voltage with a PI loop on the ammeter current and publishes it, stamped with
the stamp of the reading it reacts to (the rig's stamp rule: a zero stamp also works and means
"now"). Start the rig for it, then this file:

    magbrake rig --mode realtime --no-sequence            # the rig, real time, 1 kHz
    python examples/brake_controller.py --ros-args -p setpoint_a:=30.0

The rig's watchdog puts the supply in its safe state 0.5 s after the last valid command, so
stopping this controller de-energises the rig.
"""
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from magbrake_msgs.msg import InstrumentReadings, SupplyCommand


class BrakeController(Node):
    def __init__(self) -> None:
        super().__init__("brake_controller")
        self.setpoint_a: float = self.declare_parameter("setpoint_a", 40.0).value  # [A]
        self.kp_v_per_a: float = self.declare_parameter("kp_v_per_a", 0.2).value  # [V/A]
        self.ki_v_per_a_s: float = self.declare_parameter("ki_v_per_a_s", 20.0).value  # [V/(A s)]
        self.resistance_ohm: float = self.declare_parameter(
            "feedforward_resistance_ohm", 0.575).value
        self.max_voltage_v: float = self.declare_parameter("max_voltage_v", 48.0).value  # [V]
        self.integral_a_s = 0.0
        self.last_stamp_s = None
        self.command = self.create_publisher(SupplyCommand, "/magbrake/command/supply_voltage",
                                             QoSProfile(depth=10))  # reliable, as the rig's
        # Readings are published reliably; a best-effort subscription also matches and never
        # makes the rig wait.
        self.create_subscription(InstrumentReadings, "/magbrake/instruments/readings",
                                 self.on_reading,
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))

    def on_reading(self, reading: InstrumentReadings) -> None:
        stamp_s = reading.header.stamp.sec + 1e-9 * reading.header.stamp.nanosec
        dt_s = 0.0 if self.last_stamp_s is None else stamp_s - self.last_stamp_s
        if dt_s < 0.0:
            return  # an older sample arriving late
        self.last_stamp_s = stamp_s
        error_a = self.setpoint_a - reading.ammeter_current_a
        feedforward_v = self.setpoint_a * self.resistance_ohm
        integral = self.integral_a_s + error_a * dt_s
        voltage_v = feedforward_v + self.kp_v_per_a * error_a + self.ki_v_per_a_s * integral
        if 0.0 <= voltage_v <= self.max_voltage_v:
            self.integral_a_s = integral  # integrate only while not saturated (anti-windup)
        voltage_v = min(max(voltage_v, 0.0), self.max_voltage_v)
        command = SupplyCommand(supply_voltage_v=voltage_v)
        command.header.stamp = reading.header.stamp  # the reading this command reacts to
        self.command.publish(command)


def main() -> None:
    rclpy.init()
    node = BrakeController()
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
