"""Fixtures of the bridge tests (helpers live in bridge_helpers.py)."""
from __future__ import annotations

import numpy as np
import pytest
from rosproc import Processes, new_domain_id, ros_env

from rig_bridge.typestore import magbrake_typestore


@pytest.fixture(autouse=True)
def _seed() -> None:
    np.random.seed(1234)


@pytest.fixture(scope="session")
def store():
    return magbrake_typestore()


@pytest.fixture
def domain_id() -> int:
    """A ROS domain of the test's own (see rosproc.new_domain_id)."""
    return new_domain_id()


@pytest.fixture
def procs(tmp_path, domain_id):
    """Processes of the test, on its domain; none is left when it ends."""
    logs = tmp_path / "logs"
    logs.mkdir()
    p = Processes(ros_env(domain_id, logs), logs)
    yield p
    p.cleanup()
