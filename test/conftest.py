"""Shared fixtures. Randomness is seeded per test; warnings are errors (pyproject)."""
import numpy as np
import pytest


@pytest.fixture(autouse=True)
def _seed():
    np.random.seed(20261213)
