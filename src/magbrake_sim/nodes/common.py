"""What every node of the rig graph shares: parameters with descriptors, message <-> numpy
conversion, the lockstep participant base class and diagnostics.

The lockstep protocol (docs/nodes.md): the clock publishes ``Tick(n)``; a participant computes
tick n as soon as the clock has opened it and every input it needs for n has arrived (inputs
are keyed by the ``tick`` field of the messages, so cross-topic delivery order does not
matter), publishes its outputs stamped ``t_n = n dt`` and acknowledges with ``StepDone(n)``.
Delivery is at least once: the clock re-publishes a tick that does not complete in time, and a
participant then re-publishes its outputs and its acknowledgement of that tick (receivers key
by tick, so duplicates are harmless). This also covers endpoints still being discovered.
"""
from __future__ import annotations

import array
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.parameter import Parameter

from magbrake_msgs.msg import StepDone, Tick

from ..config import RigConfig, load_config
from ..em.base import MagneticState
from .qos import qos_of
from .topics import DIAGNOSTICS, STEP_DONE, TICK

__all__ = ["make_executor", "spin_node", "ParamSpec", "declare", "farray", "nparray", "stamp_of",
           "time_ns_of", "load_rig_config", "magnetic_from_msg", "Participant",
           "LifecycleParticipant", "DiagnosticsReporter", "STEADY", "RuntimeStats"]

STEADY = ClockType.STEADY_TIME
DIAGNOSTICS_PERIOD_S = 1.0  # wall-clock period of /diagnostics
RESEND_HISTORY_TICKS = 2  # outputs kept for re-publication on a repeated tick


@dataclass(frozen=True)
class ParamSpec:
    """A parameter declared up front: typed default, description, optional range."""

    name: str
    default: Any
    description: str
    min_value: float | int | None = None
    max_value: float | int | None = None
    read_only: bool = False  # structure of the graph: fixed once the node runs

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.min_value is not None or self.max_value is not None:
            lo = self.min_value if self.min_value is not None else -1e300
            hi = self.max_value if self.max_value is not None else 1e300
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                             to_value=float(hi), step=0.0)]
        return d


def declare(node: Node, specs: Sequence[ParamSpec],
            validate: Callable[[dict[str, Any]], str | None] | None = None) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` and return their values. ``validate`` gets the would-be
    values on every change and returns a reason to refuse it (None accepts); rclpy itself
    enforces the ranges and read-only flags of the descriptors."""
    for spec in specs:
        node.declare_parameter(spec.name, spec.default, spec.descriptor())
    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    if validate is not None:
        reason = validate(values)
        if reason:
            raise ValueError(f"{node.get_name()}: invalid parameters: {reason}")

    def on_set(params: list[Parameter]) -> SetParametersResult:
        proposed = dict(values)
        proposed.update({p.name: p.value for p in params if p.name in values})
        reason = validate(proposed) if validate is not None else None
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        values.update({p.name: p.value for p in params if p.name in values})
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values  # kept up to date by on_set


def make_executor() -> Any:
    """rclpy's events executor where available, for all nodes in one process: the default
    executor rebuilds its wait set (every subscription, service, timer and QoS event of every
    node) on each spin, which costs about a millisecond per callback with seven nodes."""
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()
    return EventsExecutor()


def spin_node(factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """main() of a node executable: init, spin until Ctrl-C or external shutdown."""
    from rclpy.executors import ExternalShutdownException

    import rclpy

    try:
        with rclpy.init(args=args):
            # The default executor here: the events executor did not exchange messages
            # between processes in our tests (rclpy 9.1.2); one-process mode uses it.
            rclpy.spin(factory())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def use_sim_time(node: Node) -> None:
    """Every node but the clock runs on simulation time (/clock)."""
    node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])


def farray(values: Any) -> array.array:
    """float64[] field value from anything array-like (the fast path of rclpy's setters)."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def nparray(field: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """numpy copy of a float64[] field, optionally reshaped."""
    a = np.array(field, dtype=np.float64)
    return a.reshape(shape) if shape is not None else a


def stamp_of(t_ns: int) -> Time:
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def time_ns_of(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def load_rig_config(path: str) -> RigConfig:
    """The rig configuration a node was pointed at ('' = the default configuration)."""
    return load_config(path or None)


def magnetic_from_msg(msg: Any, pads: int) -> MagneticState:
    """The core's MagneticState from a magbrake_msgs/MagneticState."""
    return MagneticState(
        flux_linkage_Wb=nparray(msg.flux_linkage_wb),
        incremental_inductance_H=nparray(msg.incremental_inductance_h),
        dflux_dpose=nparray(msg.dflux_dpose, (pads, 6)),
        force_N=nparray(msg.force_n, (pads, 3)), moment_Nm=nparray(msg.moment_nm, (pads, 3)),
        energy_J=nparray(msg.energy_j), coenergy_J=nparray(msg.coenergy_j),
        stats={"iterations": msg.solver.iterations, "residual": msg.solver.residual})


class RuntimeStats:
    """Wall-clock compute time per tick: mean and maximum since the last report."""

    def __init__(self) -> None:
        self.count, self.total_s, self.max_s, self.ticks = 0, 0.0, 0.0, 0

    def add(self, seconds: float) -> None:
        self.count += 1
        self.ticks += 1
        self.total_s += seconds
        self.max_s = max(self.max_s, seconds)

    def report(self) -> dict[str, str]:
        mean = self.total_s / self.count if self.count else 0.0
        out = {"ticks": str(self.ticks), "step_time_mean_s": f"{mean:.6f}",
               "step_time_max_s": f"{self.max_s:.6f}"}
        self.count, self.total_s, self.max_s = 0, 0.0, 0.0
        return out


class DiagnosticsReporter:
    """Publishes one DiagnosticStatus for a node on /diagnostics at a wall-clock period."""

    def __init__(self, node: Node, hardware_id: str,
                 collect: Callable[[], tuple[int, str, dict[str, str]]]) -> None:
        self._node, self._hardware_id, self._collect = node, hardware_id, collect
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name, qos_of(DIAGNOSTICS))
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish,
                                        clock=Clock(clock_type=STEADY))

    def publish(self) -> None:
        level, message, values = self._collect()
        status = DiagnosticStatus(level=bytes([level]), name=self._node.get_fully_qualified_name(),
                                  message=message, hardware_id=self._hardware_id,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(msg)


class _Participating:
    """Base of the nodes that take part in the lockstep exchange.

    Subclasses call :meth:`add_input` for each per-tick input, implement :meth:`ready` and
    :meth:`compute`, and call :meth:`join` at the end of their constructor. :meth:`compute`
    returns the (publisher, message) pairs of tick n; this class publishes and acknowledges.
    """

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)  # type: ignore[call-arg]
        use_sim_time(self)  # type: ignore[arg-type]
        self.opened_tick = -1  # newest tick the clock opened
        self.done_tick = -1  # newest tick this node completed
        self.dt_ns = 0
        self.inbox: dict[str, dict[int, Any]] = {}
        self._sent: dict[int, list[tuple[Any, Any]]] = {}
        self.runtime = RuntimeStats()
        self.finished = False  # set by a participant that wants the run to end after this tick
        self._ack_pub = self.create_publisher(StepDone, STEP_DONE.name, qos_of(STEP_DONE))

    def join(self) -> None:
        """Subscribe to the ticks: call last in the subclass constructor, after any warm-up
        (JIT compilation), since the clock starts once every participant subscribed."""
        self.create_subscription(Tick, TICK.name, self._on_tick, qos_of(TICK))

    # -- inputs --------------------------------------------------------------------------
    def add_input(self, key: str, msg_type: type, topic: Any) -> None:
        """Subscribe ``topic``; messages are kept by their ``tick`` field under ``key``."""
        box: dict[int, Any] = {}
        self.inbox[key] = box

        def on_message(msg: Any) -> None:
            if msg.tick > self.done_tick - RESEND_HISTORY_TICKS:
                box.setdefault(int(msg.tick), msg)
                self.try_advance()
        self.create_subscription(msg_type, topic.name, on_message, qos_of(topic))

    def has(self, key: str, tick: int) -> bool:
        return tick < 0 or tick in self.inbox[key]

    def get(self, key: str, tick: int) -> Any:
        return self.inbox[key][tick]

    # -- the tick ------------------------------------------------------------------------
    def t_ns(self, tick: int) -> int:
        return tick * self.dt_ns

    def _on_tick(self, msg: Tick) -> None:
        tick = int(msg.tick)
        self.dt_ns = int(round(msg.dt_s * 1e9))
        if tick <= self.done_tick:
            # A repeated tick: our outputs or acknowledgement may have been lost.
            for pub, out in self._sent.get(tick, []):
                pub.publish(out)
            if tick == self.done_tick:
                self._ack(tick, 0.0)
            return
        self.opened_tick = max(self.opened_tick, tick)
        self.try_advance()

    def try_advance(self) -> None:
        while self.opened_tick > self.done_tick and self.ready(self.done_tick + 1):
            tick = self.done_tick + 1
            start = time.perf_counter()
            outputs = self.compute(tick)
            for pub, out in outputs:
                pub.publish(out)
            elapsed = time.perf_counter() - start
            self.runtime.add(elapsed)
            self.done_tick = tick
            self._sent[tick] = outputs
            self._prune(tick)
            self._ack(tick, elapsed)

    def _prune(self, tick: int) -> None:
        oldest = tick - RESEND_HISTORY_TICKS
        for key in [k for k in self._sent if k < oldest]:
            del self._sent[key]
        for box in self.inbox.values():
            for key in [k for k in box if k < oldest]:
                del box[key]

    def _ack(self, tick: int, elapsed_s: float) -> None:
        ack = StepDone(node=self.get_name(), tick=tick, compute_time_s=elapsed_s,
                       finished=self.finished)
        ack.header.stamp = stamp_of(self.t_ns(tick))
        self._ack_pub.publish(ack)

    # -- for subclasses ------------------------------------------------------------------
    def ready(self, tick: int) -> bool:
        raise NotImplementedError

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        raise NotImplementedError


class Participant(_Participating, Node):
    """A lockstep participant (plain node)."""


class LifecycleParticipant(_Participating, LifecycleNode):
    """A lockstep participant that is also a managed (lifecycle) node, for the parts of the rig
    that are armed and disarmed (standard lifecycle tooling drives them)."""
