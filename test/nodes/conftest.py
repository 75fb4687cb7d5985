"""Fixtures of the rig-graph tests: an isolated ROS environment per test (own ROS_DOMAIN_ID,
discovery limited to localhost), processes in their own process group stopped with SIGINT to
the group and waited for (none left behind), and an rclpy context on the test's domain."""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
PARAMS_FILE = REPO / "config" / "rig.params.yaml"
STOP_TIMEOUT_S = 30.0  # [s] a process group must be gone this long after SIGINT
_DOMAINS = itertools.count()


def new_domain_id() -> int:
    """1-101, apart from the bridge tests' sequence (offset) and parallel runs (pid)."""
    return 1 + (os.getpid() * 7 + 50 + next(_DOMAINS)) % 101


def _group_alive(pgid: int) -> list[int]:
    """PIDs of the processes still in process group ``pgid`` (zombies excluded)."""
    from magbrake_sim.nodes.rig import process_group

    return [pid for pid, state, _ in process_group(pgid) if state != "Z"]


class Graph:
    """Processes of one test, each in a session of its own."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        self.env, self.log_dir = env, log_dir
        self.procs: list[subprocess.Popen] = []

    def start(self, name: str, *args: str) -> subprocess.Popen:
        log = open(self.log_dir / f"{name}.log", "w")
        proc = subprocess.Popen([sys.executable, *args], env=self.env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True, cwd=REPO)
        proc.log_path = self.log_dir / f"{name}.log"  # type: ignore[attr-defined]
        proc.log_file = log  # type: ignore[attr-defined]
        self.procs.append(proc)
        return proc

    def rig(self, name: str, *args: str) -> subprocess.Popen:
        return self.start(name, "-m", "magbrake_sim.nodes.rig", "--quiet", *args)

    @staticmethod
    def log(proc: subprocess.Popen) -> str:
        return proc.log_path.read_text()  # type: ignore[attr-defined]

    def wait(self, proc: subprocess.Popen, timeout_s: float) -> int:
        """Wait for a process that ends by itself; its log on failure."""
        try:
            code = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"still running after {timeout_s} s:\n{self.log(proc)}") from None
        assert code == 0, f"exit code {code}:\n{self.log(proc)}"
        return code

    def stop(self, proc: subprocess.Popen) -> None:
        """SIGINT to the process group, wait; kill what is left (and fail the test)."""
        pgid = proc.pid
        if proc.poll() is None:
            try:
                os.killpg(pgid, signal.SIGINT)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while time.monotonic() < deadline and (proc.poll() is None or _group_alive(pgid)):
            time.sleep(0.05)
        left = _group_alive(pgid)
        if left or proc.poll() is None:
            try:
                os.killpg(pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
            raise AssertionError(f"processes {left} of group {pgid} survived SIGINT:\n"
                                 f"{self.log(proc)}")
        proc.log_file.close()  # type: ignore[attr-defined]

    def cleanup(self) -> None:
        errors = []
        for proc in self.procs:
            try:
                self.stop(proc)
            except AssertionError as exc:
                errors.append(str(exc))
        assert not errors, "\n".join(errors)


@pytest.fixture
def ros_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Environment of an isolated graph (also applied to this process, for rclpy probes)."""
    domain = new_domain_id()
    values = {"ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
              "ROS_LOG_DIR": str(tmp_path / "ros_log"), "PYTHONUNBUFFERED": "1"}
    for key, value in values.items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    return dict(os.environ)


@pytest.fixture
def graph(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Graph]:
    g = Graph(ros_env, tmp_path)
    try:
        yield g
    finally:
        g.cleanup()


@pytest.fixture
def probe(ros_env: dict[str, str]) -> Iterator[Any]:
    """An rclpy node in this process on the test's domain, with a spin-until helper."""
    import rclpy
    from rclpy.node import Node

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(ros_env["ROS_DOMAIN_ID"]))
    node = Node("test_probe", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            executor.spin_once(timeout_sec=0.05)

    node.spin_until = spin_until  # type: ignore[attr-defined]
    try:
        yield node
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


@pytest.fixture
def rig_config(tmp_path: Path) -> Callable[..., Path]:
    """Writes a rig configuration file: the default one with dotted-path changes."""
    def write(name: str = "rig.yaml", **changes: Any) -> Path:
        from magbrake_sim.config import load_config

        cfg = load_config().with_changes(**changes) if changes else load_config()
        path = tmp_path / name
        path.write_text(yaml.safe_dump(cfg.model_dump(mode="json", exclude={"source"})))
        return path
    return write
