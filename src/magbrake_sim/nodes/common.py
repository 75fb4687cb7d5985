"""What every node of the rig graph shares: parameters with descriptors, message <-> numpy
conversion, the lockstep participant base class and diagnostics.

The lockstep protocol (docs/nodes.md): the clock publishes ``Tick(n)``, which opens every tick up
to n; a participant computes tick k as soon as the clock has opened it and every input it needs
for k has arrived (inputs are keyed by the ``tick`` field of the messages, so cross-topic
delivery order does not matter), publishes its outputs stamped ``t_k = k dt`` and acknowledges
with ``StepDone(k)``, which acknowledges every tick up to k. It sends that acknowledgement when
it has computed every open tick, when k is a multiple of half the window the clock opens
(:attr:`Participant.ack_stride`), or when it reports that it finished, so that a window of
open ticks costs a few messages, not one per tick and participant. Delivery is at least once:
the clock re-publishes its newest Tick when the ticks do not complete in time, and a
participant then re-publishes its recent outputs and its acknowledgement (receivers key by
tick, so duplicates are harmless). This also covers endpoints still being discovered, and it
is how the clock tells a live participant from one that stopped answering.
"""
from __future__ import annotations

import array
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode
from rclpy.node import Node
from rclpy.parameter import Parameter

from magbrake_msgs.msg import StepDone, Tick

from ..config import RigConfig, load_config
from ..em.base import MagneticState
from .cdr import CdrReader
from .qos import qos_of
from .topics import DIAGNOSTICS, STEP_DONE, TICK

__all__ = ["MAX_LOOKAHEAD_TICKS", "EXECUTOR_ENV", "make_executor",
           "spin_until_shutdown", "freeze_heap", "single_thread_blas", "spin_node",
           "ParamSpec", "declare", "farray", "nparray", "stamp_of", "set_stamp", "time_ns_of",
           "load_rig_config", "magnetic_from_msg", "MessageRing", "Participant",
           "LifecycleParticipant", "DiagnosticsReporter", "STEADY", "RuntimeStats",
           "ShutdownRequest", "SHUTDOWN", "init_without_signal_handlers", "SinceLast"]

STEADY = ClockType.STEADY_TIME
DIAGNOSTICS_PERIOD_S = 1.0  # wall-clock period of /diagnostics
MAX_LOOKAHEAD_TICKS = 64  # most ticks the clock keeps open ahead of the acknowledged ones
RESEND_MARGIN_TICKS = 2  # outputs kept for re-publication: the open window plus this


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


EXECUTOR_ENV = "MAGBRAKE_EXECUTOR"  # events (default) | default: rclpy's SingleThreadedExecutor
SPIN_TIMEOUT_S = 0.1  # longest wait of one spin: how soon Ctrl-C / shutdown is noticed [s]


def make_executor(kind: str | None = None) -> Any:
    """The executor of a node process (or of all nodes in one process).

    ``events`` (default): rclpy's events executor, which dispatches from C++ queues filled by
    the middleware's listeners. ``default``: rclpy's SingleThreadedExecutor, which rebuilds its
    wait set (every subscription, service, timer and QoS event of every node) in Python on each
    spin (its CPU time per callback: benchmarks/results_nodes.md). ``kind`` None reads
    the environment variable MAGBRAKE_EXECUTOR, so that ``rig`` chooses it for its children.
    """
    import os

    kind = kind or os.environ.get(EXECUTOR_ENV) or "events"
    if kind not in ("events", "default"):
        raise ValueError(f"{EXECUTOR_ENV}: 'events' or 'default', not '{kind}'")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # pragma: no cover - older rclpy
            pass
        else:
            return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


class ShutdownRequest:
    """SIGINT and SIGTERM as a request to stop: a flag that the spin loops check.

    rclpy's own handlers raise KeyboardInterrupt wherever the main thread happens to be; inside
    a callback that the events executor runs from C++ (pybind11) that exception cannot
    propagate and the process aborts (``terminate called after throwing an instance of
    'pybind11::error_already_set'``). A handler that only sets a flag is safe anywhere: the
    loop sees it within one bounded wait (SPIN_TIMEOUT_S) and the node is destroyed before the
    context, so that nothing publishes after shutdown."""

    SIGNALS = ("SIGINT", "SIGTERM")

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def install(self) -> "ShutdownRequest":
        """Handle SIGINT and SIGTERM from now on (main thread only; elsewhere a no-op)."""
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                number = getattr(signal, name)
                self._previous.setdefault(number, signal.signal(number, self._on_signal))
        return self

    def restore(self) -> None:
        """Put back the handlers that were there before :meth:`install`."""
        import signal

        for number, handler in self._previous.items():
            signal.signal(number, handler)
        self._previous.clear()

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.requested = True

    def __bool__(self) -> bool:
        return self.requested


SHUTDOWN = ShutdownRequest()  # the process's request, shared by every spin loop in it


def init_without_signal_handlers(args: list[str] | None = None) -> Any:
    """``rclpy.init`` for a process that stops on :data:`SHUTDOWN` (installed here) instead of
    rclpy's signal handlers; use as a context manager, as ``rclpy.init``."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    SHUTDOWN.install()
    return rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def spin_until_shutdown(executor: Any, done: Callable[[], bool] = lambda: False) -> None:
    """Spin in bounded waits until a shutdown is requested (:data:`SHUTDOWN`: Ctrl-C,
    SIGTERM), the context shuts down, or ``done()``.

    The events executor's own ``spin()`` (rclpy 9.1.2) neither delivered messages between
    processes nor returned on SIGINT in our tests; bounded ``spin_once`` calls do both, with
    either executor."""
    import rclpy

    while not SHUTDOWN.requested and rclpy.ok() and not done():
        executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)


def freeze_heap() -> None:
    """Move everything allocated so far (modules, numba, scipy, the configuration: hundreds of
    thousands of objects) out of the garbage collector's reach, so that the collections that the
    per-tick messages trigger do not traverse it again and again (their share of a node's CPU
    time: benchmarks/results_nodes.md). Call once, after start-up."""
    import gc

    gc.collect()
    gc.freeze()


_BLAS_THREAD_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
                        "openblas_set_num_threads64_", "openblas_set_num_threads")


def single_thread_blas() -> list[str]:
    """Limit the OpenBLAS libraries loaded in this process (numpy's and scipy's) to one thread,
    unless OPENBLAS_NUM_THREADS is set. A node's linear algebra is small (n x n for n pads)
    and the graph's parallelism is its processes: on a shared 2-core machine OpenBLAS' worker
    threads spin against the other processes and slow such a solve many times over. Returns
    the libraries changed."""
    import ctypes
    import os

    if os.environ.get("OPENBLAS_NUM_THREADS"):
        return []
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps
                            if "openblas" in line.lower() and ".so" in line})
    except OSError:  # pragma: no cover - not Linux
        return []
    changed = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:  # pragma: no cover
            continue
        setter = next((getattr(lib, name) for name in _BLAS_THREAD_SETTERS
                       if hasattr(lib, name)), None)
        if setter is not None:
            setter(1)
            changed.append(path)
    return changed


def spin_node(factory: Callable[[], Node], args: list[str] | None = None) -> None:
    """main() of a node executable: init, spin until Ctrl-C (SIGINT), SIGTERM or external
    shutdown, then destroy the node before the context (exit code 0 in each case)."""
    from rclpy.executors import ExternalShutdownException

    node: Node | None = None
    executor: Any = None
    try:
        with init_without_signal_handlers(args):
            single_thread_blas()
            executor = make_executor()
            try:
                if not SHUTDOWN.requested:  # a signal during start-up (imports, warm-up)
                    node = factory()
                    executor.add_node(node)
                    freeze_heap()
                    spin_until_shutdown(executor)
            finally:
                executor.shutdown()
                if node is not None:
                    node.destroy_node()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # a signal before the handlers were installed, or rclpy shut down elsewhere
    finally:
        SHUTDOWN.restore()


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


def set_stamp(header: Any, t_ns: int) -> None:
    """Set ``header.stamp`` to ``t_ns`` in place (no new Time message)."""
    stamp = header.stamp
    stamp.sec, stamp.nanosec = int(t_ns // 1_000_000_000), int(t_ns % 1_000_000_000)


# Message objects are reused after this many ticks: more than a participant keeps for
# re-publication (the largest window plus the margin), so a kept message is never refilled.
RING_TICKS = 2 * (MAX_LOOKAHEAD_TICKS + RESEND_MARGIN_TICKS)


class MessageRing:
    """Per-tick message objects of one type, built once and refilled.

    Building a generated message runs its ``__init__`` in Python (a default for every field,
    nested headers, checks); refilling the fields of one built earlier costs a third of that.
    ``publish`` serialises at once, so a message can be refilled as soon as it is no longer
    kept for re-publication (:data:`RING_TICKS`). Every field must be set on each use."""

    def __init__(self, msg_type: type) -> None:
        self._type = msg_type
        self._ring: dict[int, Any] = {}

    def at(self, tick: int, /, **fields: Any) -> Any:
        """The message of ``tick`` with ``fields`` set (through the generated setters)."""
        slot = tick % RING_TICKS
        msg = self._ring.get(slot)
        if msg is None:
            msg = self._ring[slot] = self._type()
        for name, value in fields.items():
            setattr(msg, name, value)
        return msg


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


class SinceLast:
    """Counts since the previous report, for diagnostics whose level reflects the recent
    window while the values keep the totals."""

    def __init__(self) -> None:
        self._reported: dict[str, int] = {}

    def __call__(self, key: str, total: int) -> int:
        """``total`` minus the total given for ``key`` at the previous call."""
        new = total - self._reported.get(key, 0)
        self._reported[key] = total
        return new


class DiagnosticsReporter:
    """Publishes one DiagnosticStatus for a node on /diagnostics at a wall-clock period.

    The header is stamped in simulation time (``sim_time_ns``, else the node's clock, which is
    /clock for every node but the clock), the same time base as every other message of the
    graph; the wall-clock time goes into the values as ``wall_time_s`` (seconds since the
    epoch). The period is kept by a timer; a node whose timers may be starved (the clock, by
    its pace timer) also calls :meth:`publish_if_late` from its own callbacks."""

    LATE_PERIODS = 1.5  # publish_if_late: this many periods without a report

    def __init__(self, node: Node, hardware_id: str,
                 collect: Callable[[], tuple[int, str, dict[str, str]]],
                 sim_time_ns: Callable[[], int] | None = None) -> None:
        self._node, self._hardware_id, self._collect = node, hardware_id, collect
        self._sim_time_ns = sim_time_ns
        self._last_wall = time.monotonic()
        self._pub = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name, qos_of(DIAGNOSTICS))
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish,
                                        clock=Clock(clock_type=STEADY))

    def publish_if_late(self, now: float | None = None) -> bool:
        """Publish if the timer has not for LATE_PERIODS periods (``now``: time.monotonic())."""
        now = time.monotonic() if now is None else now
        if now - self._last_wall < self.LATE_PERIODS * DIAGNOSTICS_PERIOD_S:
            return False
        self.publish()
        return True

    def publish(self) -> None:
        self._last_wall = time.monotonic()
        level, message, values = self._collect()
        values = {**values, "wall_time_s": f"{time.time():.6f}"}
        status = DiagnosticStatus(level=bytes([level]), name=self._node.get_fully_qualified_name(),
                                  message=message, hardware_id=self._hardware_id,
                                  values=[KeyValue(key=k, value=v) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        t_ns = (self._sim_time_ns() if self._sim_time_ns is not None
                else self._node.get_clock().now().nanoseconds)
        set_stamp(msg.header, t_ns)
        self._pub.publish(msg)


if TYPE_CHECKING:
    _NodeBase = Node  # the mixin is always combined with a Node (Participant and the lifecycle one)
else:
    _NodeBase = object


class _Participating(_NodeBase):
    """Base of the nodes that take part in the lockstep exchange.

    Subclasses call :meth:`add_input` for each per-tick input, implement :meth:`ready` and
    :meth:`compute`, and call :meth:`join` at the end of their constructor. :meth:`compute`
    returns the (publisher, message) pairs of tick n; this class publishes and acknowledges.
    """

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        use_sim_time(self)
        self.opened_tick = -1  # newest tick the clock opened
        self.done_tick = -1  # newest tick this node completed
        self.window = 1  # largest number of ticks one Tick message opened
        self.dt_ns = 0
        self.inbox: dict[str, dict[int, Any]] = {}
        self._sent: dict[int, list[tuple[Any, Any]]] = {}
        self._pruned_below = 0  # every tick below this is gone from _sent and the inbox
        self.runtime = RuntimeStats()
        self.finished = False  # set by a participant that wants the run to end after this tick
        self._reported_finished = False
        self._ack_pub = self.create_publisher(StepDone, STEP_DONE.name, qos_of(STEP_DONE))

    def join(self) -> None:
        """Subscribe to the ticks: call last in the subclass constructor, after any warm-up
        (JIT compilation), since the clock starts once every participant subscribed."""
        self.subscribe_decoded(Tick, TICK, self._on_tick)

    def subscribe_decoded(self, msg_type: type, topic: Any, callback: Callable[[Any], None],
                          qos: Any = None) -> Any:
        """Subscribe ``topic`` for ``callback``, which gets the message decoded from its bytes by
        :class:`.cdr.CdrReader` (same field names; arrays for sequences): a third to a half of
        the cost of rclpy building the message object, on every input of every tick. ``qos``
        replaces the topic's profile (e.g. a deeper queue for a passive subscriber)."""
        read = CdrReader(msg_type)
        return self.create_subscription(msg_type, topic.name, lambda data: callback(read(data)),
                                        qos if qos is not None else qos_of(topic), raw=True)

    # -- inputs --------------------------------------------------------------------------
    def add_input(self, key: str, msg_type: type, topic: Any, qos: Any = None) -> None:
        """Subscribe ``topic``; messages are kept by their ``tick`` field under ``key``."""
        self.inbox[key] = {}

        def on_message(msg: Any) -> None:
            self.on_input(key, msg)
            self.try_advance()
        self.subscribe_decoded(msg_type, topic, on_message, qos)

    def on_input(self, key: str, msg: Any) -> None:
        """Keep an input message of ``key`` by its tick (a passive subscriber also opens it)."""
        self.keep(key, int(msg.tick), msg)

    def keep(self, key: str, tick: int, value: Any) -> None:
        """Store the input ``value`` of ``tick`` under ``key`` (the first one wins), unless it
        is older than the ticks kept (:meth:`_prune` has dropped those already)."""
        if tick > self.done_tick - self.history_ticks:
            self.inbox[key].setdefault(tick, value)

    def has(self, key: str, tick: int) -> bool:
        return tick < 0 or tick in self.inbox[key]

    def get(self, key: str, tick: int) -> Any:
        return self.inbox[key][tick]

    # -- the tick ------------------------------------------------------------------------
    def t_ns(self, tick: int) -> int:
        return tick * self.dt_ns

    @property
    def history_ticks(self) -> int:
        """Ticks of outputs and inputs kept: the open window and a margin."""
        return self.window + RESEND_MARGIN_TICKS

    @property
    def ack_stride(self) -> int:
        """Acknowledge every this many ticks: half the widest window a Tick opened, so that the
        clock can extend the window before the participants run out of open ticks (lookahead 16:
        every 8 ticks), with one acknowledgement per participant and half-window."""
        return max(1, self.window // 2)

    def _on_tick(self, msg: Tick) -> None:
        tick = int(msg.tick)
        self.dt_ns = int(round(msg.dt_s * 1e9))
        if tick <= self.opened_tick:
            # A repeated tick: outputs or acknowledgements may have been lost.
            for sent_tick in sorted(self._sent):
                for pub, out in self._sent[sent_tick]:
                    pub.publish(out)
            if self.done_tick >= 0:
                self._ack(self.done_tick, 0.0)
            self.try_advance()
            return
        self.window = max(self.window, tick - max(self.opened_tick, self.done_tick))
        self.opened_tick = tick
        self.try_advance()

    def try_advance(self) -> None:
        while self.opened_tick > self.done_tick and self.ready(self.done_tick + 1):
            tick = self.done_tick + 1
            start = time.perf_counter()
            outputs = self.compute(tick)
            for pub, out in outputs:
                pub.publish(out)
            later = self.compute_after(tick)  # off the critical path: after the publication
            for pub, out in later:
                pub.publish(out)
            if later:
                outputs = outputs + later
            elapsed = time.perf_counter() - start
            self.runtime.add(elapsed)
            self.done_tick = tick
            self._sent[tick] = outputs
            self._prune(tick)
            if tick == self.opened_tick or tick % self.ack_stride == 0 or \
                    (self.finished and not self._reported_finished):
                self._reported_finished = self.finished
                self._ack(tick, elapsed)

    def _prune(self, tick: int) -> None:
        # Ticks leave the history in order, so drop them by key instead of scanning every box
        # on every tick; keep() refuses inputs older than that.
        oldest = tick - self.history_ticks
        boxes = list(self.inbox.values())
        for old in range(self._pruned_below, oldest):
            self._sent.pop(old, None)
            for box in boxes:
                box.pop(old, None)
        self._pruned_below = max(self._pruned_below, oldest)

    acknowledges = True  # a passive subscriber (not a participant of the clock) does not

    def _ack(self, tick: int, elapsed_s: float) -> None:
        if not self.acknowledges:
            return
        ack = StepDone(node=self.get_name(), tick=tick, compute_time_s=elapsed_s,
                       finished=self.finished)
        ack.header.stamp = stamp_of(self.t_ns(tick))
        self._ack_pub.publish(ack)

    # -- for subclasses ------------------------------------------------------------------
    def ready(self, tick: int) -> bool:
        raise NotImplementedError

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        raise NotImplementedError

    def compute_after(self, tick: int) -> list[tuple[Any, Any]]:
        """Outputs of tick n that no participant waits for (/tf, status), built and published
        after those of :meth:`compute`; kept for re-publication alike."""
        return []


class Participant(_Participating, Node):
    """A lockstep participant (plain node)."""


class LifecycleParticipant(_Participating, LifecycleNode):
    """A lockstep participant that is also a managed (lifecycle) node, for the parts of the rig
    that are armed and disarmed (standard lifecycle tooling drives them)."""
