"""Mesh refinement: flux linkage and force converge at an observed order (reported).

Uniform refinement of a coarse graded mesh, h = H, H/2, H/3 (every cell split m³ times).
For lowest-order edge elements the energy-like quantities converge at O(h²) on smooth
solutions; the iron corners (re-entrant edges of high-permeability material) limit it to
about O(h^(4/3)), and the Maxwell-stress force on a surface converges more slowly still.
"""
from __future__ import annotations

import pytest
from scipy.optimize import brentq

from magbrake_sim.fem import (
    MagnetostaticProblem,
    PadGeometry,
    build_mesh,
    maxwell_force,
    pad_geometry,
)

MIN_ORDER_FLUX = 0.9  # observed 1.22
MIN_ORDER_FORCE = 0.35  # observed 0.54 (Maxwell stress on a surface of averaged B)


def observed_order(values: list[float]) -> float:
    """p from q(H), q(H/2), q(H/3) assuming q(h) = q* + C h^p."""
    d1, d2 = values[0] - values[1], values[1] - values[2]
    ratio = d1 / d2
    return brentq(lambda p: (1 - 2.0 ** -p) / (2.0 ** -p - 3.0 ** -p) - ratio, 0.05, 6.0)


@pytest.mark.slow
def test_flux_and_force_converge_under_refinement() -> None:
    p = PadGeometry(pad_mu_r=1000.0, rail_mu_r=1000.0, min_size_m=0.012, max_size_m=0.06,
                    growth_rate=2.5, air_margin_m=0.06)
    geo = pad_geometry(p, 0.004)
    psi, force = [], []
    for m in (1, 2, 3):
        prob = MagnetostaticProblem(geo, mesh=build_mesh(geo, p.mesh_controls(), subdivide=m))
        sol = prob.solve({"winding": 5.0})
        psi.append(sol.flux_linkage_Wb("winding"))
        force.append(maxwell_force(sol, "pad").force_N[1])
    # monotone convergence (differences shrink), then the rate
    assert abs(psi[1] - psi[2]) < abs(psi[0] - psi[1])
    assert abs(force[1] - force[2]) < abs(force[0] - force[1])
    p_psi, p_force = observed_order(psi), observed_order(force)
    print(f"observed order: flux linkage {p_psi:.2f}, force {p_force:.2f}")
    assert p_psi > MIN_ORDER_FLUX
    assert p_force > MIN_ORDER_FORCE
