"""Shared coarse pad problems for the FEM accuracy tests (module-level caches keep the whole
directory within a few minutes on two cores)."""
from __future__ import annotations

import numpy as np
import pytest

from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, pad_geometry

# Coarse but resolved: the gap and pole edges get cells of min_size, growing 1.5x outwards.
COARSE = dict(min_size_m=0.004, max_size_m=0.04, growth_rate=1.6, air_margin_m=0.08)  # = defaults


@pytest.fixture(scope="session")
def coarse() -> dict:
    return dict(COARSE)


@pytest.fixture(autouse=True)
def _seed() -> None:
    np.random.seed(5)


@pytest.fixture(scope="session")
def nonlinear_pad():
    """Quarter model of the default pad at 1.5 mm and 40 A (saturating), and its solution."""
    p = PadGeometry(**COARSE)
    prob = MagnetostaticProblem(pad_geometry(p, 0.0015), p.mesh_controls())
    return p, prob, prob.solve({"winding": 40.0})
