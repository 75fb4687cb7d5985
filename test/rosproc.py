"""Helpers of the node tests: isolated ROS environment, processes in their own process group
stopped with SIGINT and waited for, an in-process rclpy context on the test's domain."""
from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

_DOMAINS = itertools.count()
STOP_TIMEOUT_S = 30.0  # [s] a node must exit this long after SIGINT
MATCH_TIMEOUT_S = 30.0  # [s] deadline for discovery/matching


def new_domain_id() -> int:
    """A domain of this test of its own (1-101), apart from parallel runs (by pid)."""
    return 1 + (os.getpid() * 7 + next(_DOMAINS)) % 101


def ros_env(domain_id: int, log_dir: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(log_dir), PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    return env


class Processes:
    """Starts processes in new sessions; :meth:`cleanup` leaves none behind."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        self.env, self.log_dir, self.procs = env, log_dir, []

    def start(self, name: str, *args: str) -> subprocess.Popen:
        out = open(self.log_dir / f"{name}.log", "w")  # closed by cleanup
        proc = subprocess.Popen([sys.executable, *args], env=self.env, stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True, text=True)
        proc.log_path = self.log_dir / f"{name}.log"  # type: ignore[attr-defined]
        proc.log_file = out  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    @staticmethod
    def log(proc: subprocess.Popen) -> str:
        return proc.log_path.read_text()  # type: ignore[attr-defined]

    def wait_for_line(self, proc: subprocess.Popen, text: str,
                      timeout_s: float = MATCH_TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        while text not in self.log(proc):
            if proc.poll() is not None:
                raise AssertionError(f"process exited ({proc.returncode}) before {text!r}:\n"
                                     + self.log(proc))
            if time.monotonic() > deadline:
                raise AssertionError(f"no {text!r} within {timeout_s} s:\n" + self.log(proc))
            time.sleep(0.05)

    def send(self, proc: subprocess.Popen, sig: int) -> None:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, proc: subprocess.Popen, sig: int = signal.SIGINT) -> int:
        """SIGINT to the process group, then wait; SIGKILL if it does not exit in time."""
        if proc.poll() is None:
            self.send(proc, sig)
            try:
                proc.wait(STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.send(proc, signal.SIGKILL)
                proc.wait()
                raise AssertionError(f"did not stop on signal {sig}:\n" + self.log(proc)) from None
        return proc.returncode

    def cleanup(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                self.send(proc, signal.SIGKILL)
                proc.wait()
            self.send(proc, signal.SIGKILL)  # a re-executed child left in the group
            proc.log_file.close()  # type: ignore[attr-defined]


def spin_until(executor, predicate: Callable[[], bool], timeout_s: float = MATCH_TIMEOUT_S,
               what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} not reached within {timeout_s} s")
        executor.spin_once(timeout_sec=0.02)


@contextlib.contextmanager
def in_process_node(domain_id: int, name: str):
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
