"""Saturation and the solver's refusal to return unconverged results."""
from __future__ import annotations

import pytest

from magbrake_sim.errors import SolverError
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, maxwell_force, pad_geometry


def test_force_saturates_with_current(coarse) -> None:
    p = PadGeometry(**coarse)
    prob = MagnetostaticProblem(pad_geometry(p, 0.001), p.mesh_controls())
    forces, a0 = {}, None
    for i in (1.0, 2.0, 20.0, 80.0):
        sol = prob.solve({"winding": i}, a0=a0)
        forces[i] = -maxwell_force(sol, "pad").force_N[1]
        a0 = sol.a
    # unsaturated: F ∝ i² (within 5 %); saturated: far below the i² growth
    assert forces[2.0] / forces[1.0] == pytest.approx(4.0, rel=0.05)
    assert forces[1.0] < forces[2.0] < forces[20.0] < forces[80.0]
    assert forces[80.0] / forces[20.0] < 0.25 * (80.0 / 20.0) ** 2


def test_unconverged_solve_raises_or_flags(nonlinear_pad) -> None:
    _, prob, _ = nonlinear_pad
    with pytest.raises(SolverError, match="did not converge"):
        prob.solve({"winding": 60.0}, max_iterations=1)
    sol = prob.solve({"winding": 60.0}, max_iterations=1, strict=False)
    assert not sol.converged
    assert sol.newton.residuals[-1] > 2.5e-6
