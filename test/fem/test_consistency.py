"""Self-consistency that does not need a reference: energy identities, two force methods,
action and reaction, symmetry models against the full model, ∂ψ/∂i against a difference."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from magbrake_sim.fem import (
    MagnetostaticProblem,
    PadGeometry,
    maxwell_force,
    pad_geometry,
    virtual_work_force,
)

FORCE_METHODS_RTOL = 0.02  # MST on a surface vs virtual work of the co-energy
ACTION_REACTION_RTOL = 2e-3  # pad vs rail enclosures are different surfaces
SYMMETRY_RTOL = 1e-6  # the half/quarter meshes are exact restrictions of the full mesh
ENERGY_RTOL = 1e-8
INDUCTANCE_RTOL = 1e-4


def test_linear_flux_linkage_times_current_is_twice_the_energy(coarse) -> None:
    p = PadGeometry(pad_mu_r=800.0, rail_mu_r=400.0, **coarse)
    sol = MagnetostaticProblem(pad_geometry(p, 0.002), p.mesh_controls()).solve(
        {"winding": 7.0})
    psi = sol.flux_linkage_Wb("winding")
    assert sol.energy_J() > 0
    assert psi * 7.0 / 2 == pytest.approx(sol.energy_J(), rel=ENERGY_RTOL)
    assert sol.coenergy_J() == pytest.approx(sol.energy_J(), rel=ENERGY_RTOL)
    # incremental inductance of a linear problem is ψ / i
    L = sol.incremental_inductance_H()["winding"]["winding"]
    assert L == pytest.approx(psi / 7.0, rel=ENERGY_RTOL)


def test_nonlinear_energy_and_coenergy_split(nonlinear_pad) -> None:
    _, _, sol = nonlinear_pad
    psi = sol.flux_linkage_Wb("winding")
    # W + W' = ψ i exactly; saturation makes W' > W (B(H) is concave)
    assert sol.energy_J() + sol.coenergy_J() == pytest.approx(psi * 40.0, rel=1e-6)
    assert sol.coenergy_J() > 1.01 * sol.energy_J()


def test_two_force_methods_agree(nonlinear_pad) -> None:
    _, prob, sol = nonlinear_pad
    mst = maxwell_force(sol, "pad").force_N[1]
    vw = virtual_work_force(prob, sol, "pad", 1, delta=2e-6)
    assert mst < 0  # attraction
    assert vw == pytest.approx(mst, rel=FORCE_METHODS_RTOL)


def test_force_on_pad_is_minus_force_on_rail(nonlinear_pad) -> None:
    _, _, sol = nonlinear_pad
    pad = maxwell_force(sol, "pad")
    rail = maxwell_force(sol, "rail")
    assert np.linalg.norm(pad.force_N + rail.force_N) < ACTION_REACTION_RTOL * abs(
        pad.force_N[1])


def test_incremental_inductance_matches_difference_of_flux(nonlinear_pad) -> None:
    _, prob, sol = nonlinear_pad
    di = 1e-3
    up = prob.solve({"winding": 40.0 + di}, a0=sol.a, rtol=1e-11)
    dn = prob.solve({"winding": 40.0 - di}, a0=sol.a, rtol=1e-11)
    fd = (up.flux_linkage_Wb("winding") - dn.flux_linkage_Wb("winding")) / (2 * di)
    L = sol.incremental_inductance_H()["winding"]["winding"]
    assert L == pytest.approx(fd, rel=INDUCTANCE_RTOL)
    assert L < sol.flux_linkage_Wb("winding") / 40.0  # saturating: dψ/di < ψ/i


@pytest.mark.slow
def test_half_and_quarter_models_equal_full_model(coarse) -> None:
    base = PadGeometry(**{**coarse, "min_size_m": 0.006, "growth_rate": 2.0})
    results = {}
    for sym in ("quarter", "half", "full"):
        p = replace(base, symmetry=sym)
        prob = MagnetostaticProblem(pad_geometry(p, 0.002), p.mesh_controls())
        sol = prob.solve({"winding": 20.0})
        results[sym] = (sol.flux_linkage_Wb("winding"), sol.coenergy_J(),
                        maxwell_force(sol, "pad").force_N, maxwell_force(sol, "rail").force_N,
                        maxwell_force(sol, "pad").moment_Nm, prob.mesh.n_cells)
    full = results["full"]
    for sym in ("quarter", "half"):
        r = results[sym]
        assert r[5] < full[5]
        assert r[0] == pytest.approx(full[0], rel=SYMMETRY_RTOL)
        assert r[1] == pytest.approx(full[1], rel=SYMMETRY_RTOL)
        np.testing.assert_allclose(r[2], full[2], rtol=0, atol=SYMMETRY_RTOL * abs(full[2][1]))
        np.testing.assert_allclose(r[3], full[3], rtol=0, atol=SYMMETRY_RTOL * abs(full[2][1]))
        np.testing.assert_allclose(r[4], full[4], rtol=0, atol=1e-6 * abs(full[2][1]) * 0.1)


def test_pitched_pad_moment_matches_virtual_work(coarse) -> None:
    """Half model (z = 0 plane), pad pitched by γ about z through its face centre: the
    Maxwell-stress moment M_z equals ∂W'/∂γ; attraction is destabilising: the closer (-x)
    end is pulled harder, turning the pad further in +γ."""
    p = PadGeometry(pad_mu_r=1000.0, rail_mu_r=1000.0, symmetry="half", **coarse)
    prob = MagnetostaticProblem(pad_geometry(p, 0.003), p.mesh_controls())
    pose = np.array([0, 0, 0, 0, 0, 0.01])  # 10 mrad: the +x end 0.6 mm higher
    sol = prob.moved("pad", pose).solve({"winding": 10.0})
    mst = maxwell_force(sol, "pad")
    vw = virtual_work_force(prob, sol, "pad", 5, delta=1e-5, base_pose=pose)
    assert mst.moment_Nm[2] > 0
    assert vw == pytest.approx(mst.moment_Nm[2], rel=FORCE_METHODS_RTOL)
