"""Fixtures of the bridge tests (helpers live in bridge_helpers.py)."""
from __future__ import annotations

import numpy as np
import pytest

from rig_bridge.typestore import magbrake_typestore


@pytest.fixture(autouse=True)
def _seed() -> None:
    np.random.seed(1234)


@pytest.fixture(scope="session")
def store():
    return magbrake_typestore()
