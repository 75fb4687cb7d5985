"""Fixtures of the rig-graph tests: an isolated ROS environment per test (own ROS_DOMAIN_ID,
discovery limited to localhost), processes in their own process group stopped with SIGINT to
the group and waited for (none left behind), and an rclpy context on the test's domain."""
from __future__ import annotations

import functools
import os
import subprocess
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest
import yaml
from rosproc import (
    REMOVED_ROS_VARIABLES,
    DomainIds,
    Processes,
    in_process_node,
    ros_variables,
    spin_until,
)

REPO = Path(__file__).resolve().parents[2]
PARAMS_FILE = REPO / "config" / "rig.params.yaml"
new_domain_id = DomainIds(offset=50)  # apart from the bridge tests' sequence (rosproc)


class Graph(Processes):
    """Processes of one test (rosproc.Processes), run from the repository's root."""

    def __init__(self, env: dict[str, str], log_dir: Path) -> None:
        super().__init__(env, log_dir, cwd=REPO)

    def rig(self, name: str, *args: str) -> subprocess.Popen:
        return self.start(name, "-m", "magbrake_sim.nodes.rig", "--quiet", *args)


@pytest.fixture
def ros_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Environment of an isolated graph (also applied to this process, for rclpy probes)."""
    for key, value in ros_variables(new_domain_id(), tmp_path / "ros_log").items():
        monkeypatch.setenv(key, value)
    for key in REMOVED_ROS_VARIABLES:
        monkeypatch.delenv(key, raising=False)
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
    """An rclpy node in this process on the test's domain, with
    ``spin_until(condition, timeout_s, what)`` (rosproc.spin_until on its executor)."""
    with in_process_node(int(ros_env["ROS_DOMAIN_ID"]), "test_probe") as (node, executor):
        node.spin_until = functools.partial(spin_until, executor)
        yield node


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
