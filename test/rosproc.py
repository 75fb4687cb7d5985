"""Processes and ROS contexts of the tests that start nodes (test/bridge and test/nodes):
an isolated ROS environment per test (a domain of its own, discovery limited to localhost),
processes each in a session and process group of its own with a log file, stopped with a
signal to the group and waited for until the whole group is gone (a test fails if anything
survives), and an in-process rclpy node on the test's domain.

Importable from both test trees: pytest puts ``test/`` on sys.path for ``test/conftest.py``."""
from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

STOP_TIMEOUT_S = 30.0  # [s] a process group must be gone this long after its signal
MATCH_TIMEOUT_S = 30.0  # [s] deadline for discovery/matching
SPIN_PERIOD_S = 0.02  # [s] longest wait of one executor spin while a condition is false
POLL_PERIOD_S = 0.05  # [s] between looks at a log file or a process group
REMOVED_ROS_VARIABLES = ("ROS_STATIC_PEERS",)  # peers outside the test's localhost graph


class DomainIds:
    """ROS domain ids 1-101, one per call. Each test tree has its own ``offset`` so that the
    bridge and the node tests in one pytest process take different domains; the pid keeps
    parallel pytest runs apart."""

    def __init__(self, offset: int) -> None:
        self.offset = offset
        self._count = itertools.count()

    def __call__(self) -> int:
        return 1 + (os.getpid() * 7 + self.offset + next(self._count)) % 101


new_domain_id = DomainIds(offset=0)  # the bridge tests' sequence (test/nodes: offset 50)


def ros_variables(domain_id: int, log_dir: Path) -> dict[str, str]:
    """Environment variables of an isolated graph (set them and remove
    :data:`REMOVED_ROS_VARIABLES`)."""
    return {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_LOG_DIR": str(log_dir), "PYTHONUNBUFFERED": "1"}


def ros_env(domain_id: int, log_dir: Path) -> dict[str, str]:
    """This process's environment with :func:`ros_variables` applied."""
    env = {**os.environ, **ros_variables(domain_id, log_dir)}
    for key in REMOVED_ROS_VARIABLES:
        env.pop(key, None)
    return env


def group_alive(pgid: int) -> list[int]:
    """PIDs of the processes still in process group ``pgid`` (zombies excluded)."""
    from magbrake_sim.nodes.rig import process_group

    return [pid for pid, state, _ in process_group(pgid) if state != "Z"]


class Processes:
    """Processes of one test, each in a session (and process group) of its own with its
    output in ``log_dir/<name>.log``; :meth:`cleanup` leaves none behind."""

    def __init__(self, env: dict[str, str], log_dir: Path, cwd: Path | None = None) -> None:
        self.env, self.log_dir, self.cwd = env, log_dir, cwd
        self.procs: list[subprocess.Popen] = []

    def start(self, name: str, *args: str) -> subprocess.Popen:
        """``python *args`` (this interpreter)."""
        log_path = self.log_dir / f"{name}.log"
        out = open(log_path, "w")  # closed by cleanup
        try:
            proc = subprocess.Popen([sys.executable, *args], env=self.env, stdout=out,
                                    stderr=subprocess.STDOUT, start_new_session=True,
                                    cwd=self.cwd)
        except BaseException:
            out.close()
            raise
        proc.log_path = log_path  # type: ignore[attr-defined]
        proc.log_file = out  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    @staticmethod
    def log(proc: subprocess.Popen) -> str:
        return proc.log_path.read_text()  # type: ignore[attr-defined]

    def wait_for_line(self, proc: subprocess.Popen, text: str,
                      timeout_s: float = MATCH_TIMEOUT_S) -> None:
        """Until ``text`` is in the process's log; fails if it exits or the time is up."""
        deadline = time.monotonic() + timeout_s
        while text not in self.log(proc):
            if proc.poll() is not None:
                raise AssertionError(f"process exited ({proc.returncode}) before {text!r}:\n"
                                     + self.log(proc))
            if time.monotonic() > deadline:
                raise AssertionError(f"no {text!r} within {timeout_s} s:\n" + self.log(proc))
            time.sleep(POLL_PERIOD_S)

    def wait(self, proc: subprocess.Popen, timeout_s: float) -> int:
        """Wait for a process that ends by itself with exit code 0; its log on failure."""
        try:
            code = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"still running after {timeout_s} s:\n{self.log(proc)}") from None
        assert code == 0, f"exit code {code}:\n{self.log(proc)}"
        return code

    @staticmethod
    def send(proc: subprocess.Popen, sig: int) -> None:
        """``sig`` to the process's group (nothing if the group is gone)."""
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, proc: subprocess.Popen, sig: int = signal.SIGINT) -> int:
        """``sig`` to the process group (if the process still runs), then wait until the whole
        group is gone; what is left after :data:`STOP_TIMEOUT_S` is killed and the test fails.
        Returns the process's exit code."""
        pgid = proc.pid  # start_new_session: the process leads its group
        if proc.poll() is None:
            self.send(proc, sig)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while time.monotonic() < deadline and (proc.poll() is None or group_alive(pgid)):
            time.sleep(POLL_PERIOD_S)
        left = group_alive(pgid)
        if left or proc.poll() is None:
            self.send(proc, signal.SIGKILL)
            proc.wait()
            raise AssertionError(f"processes {left} of group {pgid} survived signal "
                                 f"{signal.Signals(sig).name}:\n{self.log(proc)}")
        return proc.returncode

    def cleanup(self) -> None:
        """:meth:`stop` (SIGINT) every process; fails, after stopping all, if any survived."""
        errors = []
        for proc in self.procs:
            try:
                self.stop(proc)
            except AssertionError as exc:
                errors.append(str(exc))
            finally:
                proc.log_file.close()  # type: ignore[attr-defined]
        assert not errors, "\n".join(errors)


def spin_until(executor: Any, predicate: Callable[[], bool],
               timeout_s: float = MATCH_TIMEOUT_S, what: str = "condition") -> None:
    """Spin ``executor`` until ``predicate()`` is true; fails after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached within {timeout_s} s")
        executor.spin_once(timeout_sec=SPIN_PERIOD_S)


@contextlib.contextmanager
def in_process_node(domain_id: int, name: str) -> Iterator[tuple[Any, Any]]:
    """(node, executor) on the test's domain in a context of its own, without signal
    handlers (pytest keeps SIGINT); everything is shut down on exit."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = rclpy.create_node(name, context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        try:
            yield node, executor
        finally:
            executor.shutdown()
            node.destroy_node()
    finally:
        ctx.try_shutdown()
