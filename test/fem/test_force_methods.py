"""Force methods: surface Maxwell stress, weighted-volume Maxwell stress and virtual work; a
coil that does not move with a body keeps its source when the mesh deforms around the body."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from magbrake_sim.errors import ConfigError
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, pad_geometry
from magbrake_sim.fem.cli import _FORCE_METHODS
from magbrake_sim.fem.io import load_geometry_file
from magbrake_sim.fem.post import (
    FORCE_METHODS,
    body_forces,
    maxwell_force,
    virtual_work_force,
    volume_force,
)

POLE_IN_COIL = Path(__file__).resolve().parent / "data" / "pole_in_coil.yaml"
FORCE_METHODS_RTOL = 0.02  # surface vs volume Maxwell stress vs virtual work
# the volume form with the motion's weights is the virtual work of that motion on one mesh
# (only air cells deform): equal up to the central difference's and the solves' errors
COULOMB_RTOL = 1e-4
ACTION_REACTION_RTOL = 2e-3
# on a rotated pose the deformation's increment rotates the ramp nodes about their reference
# positions, the volume form about their moved ones: virtual displacements that differ by
# O(angle) in the ramp cells, so the two agree to O(angle) (10 mrad here), not to round-off
ROTATED_COULOMB_RTOL = 2e-3
ROUND_OFF_RTOL = 1e-10
DERIVATIVE_RTOL = 1e-6  # linear solves to the solver's tolerance
# recomputing a fixed coil's turn density on the deformed mesh moves the ends of its region
# with the body; on this geometry that shifts the virtual-work force by more than this
SOURCE_ARTEFACT_MIN = 0.05


def test_volume_force_is_coulombs_virtual_work_and_matches_the_surface(nonlinear_pad) -> None:
    _, prob, sol = nonlinear_pad
    vol = volume_force(sol, "pad")
    mst = maxwell_force(sol, "pad").force_N[1]
    vw = virtual_work_force(prob, sol, "pad", 1, delta=2e-6)
    assert vol.force_N[1] < 0
    assert vol.force_N[1] == pytest.approx(vw, rel=COULOMB_RTOL)
    assert vol.force_N[1] == pytest.approx(mst, rel=FORCE_METHODS_RTOL)
    assert np.abs(vol.force_N[[0, 2]]).max() < 1e-9 * abs(vol.force_N[1])  # symmetry
    rail = volume_force(sol, "rail").force_N
    assert np.linalg.norm(vol.force_N + rail) < ACTION_REACTION_RTOL * abs(vol.force_N[1])


def test_force_methods_by_name(nonlinear_pad) -> None:
    _, _, sol = nonlinear_pad
    assert _FORCE_METHODS == FORCE_METHODS
    np.testing.assert_array_equal(body_forces(sol, "volume")["pad"].force_N,
                                  volume_force(sol, "pad").force_N)
    with pytest.raises(ConfigError, match="expected one of mst, volume, virtual-work"):
        body_forces(sol, "surface")


@pytest.fixture(scope="module")
def pole_in_coil():
    spec = load_geometry_file(POLE_IN_COIL)
    prob = MagnetostaticProblem(spec.geometry, replace(spec.controls, min_size_m=0.003))
    return prob, prob.solve()


def test_flux_linkage_is_the_source_times_the_field(pole_in_coil) -> None:
    prob, sol = pole_in_coil
    tau = prob.tau["coil"]
    direct = float(np.sum(np.einsum("eqi,eqi->eq", sol.B, tau) * prob.basis.dx)) * prob.copies
    assert sol.flux_linkage_Wb("coil") == pytest.approx(direct, rel=ROUND_OFF_RTOL)


def test_a_fixed_coil_keeps_its_source_when_the_body_in_its_hole_moves(pole_in_coil) -> None:
    prob, sol = pole_in_coil
    step = 1e-6
    moved = [prob.moved("pole", [0, s * step, 0, 0, 0, 0]) for s in (1, -1)]
    for m in moved:
        assert m.source_unit["coil"] is prob.source_unit["coil"]
    vw = virtual_work_force(prob, sol, "pole", 1, delta=step)
    mst = maxwell_force(sol, "pole").force_N[1]
    assert vw == pytest.approx(mst, rel=FORCE_METHODS_RTOL)
    assert vw == pytest.approx(volume_force(sol, "pole").force_N[1], rel=COULOMB_RTOL)
    # the turn density evaluated on the deformed cells instead (its region's ends, mesh
    # planes across the hole, then move with the pole): a clearly different force
    for m in moved:
        m._sources()
    w = [m.solve(sol.currents_A, a0=sol.a, rtol=1e-10).coenergy_J() for m in moved]
    dragged = (w[0] - w[1]) / (2 * step)
    assert abs(dragged - mst) > SOURCE_ARTEFACT_MIN * abs(mst)


def test_volume_moment_of_a_pitched_pad_is_the_virtual_work(coarse) -> None:
    """Half model, pad pitched by 10 mrad about z: the volume form's M_z (on the moved mesh,
    about the moved reference point) matches ∂W'/∂γ and the surface integral's M_z."""
    p = PadGeometry(pad_mu_r=1000.0, rail_mu_r=1000.0, symmetry="half", **coarse)
    prob = MagnetostaticProblem(pad_geometry(p, 0.003), p.mesh_controls())
    pose = np.array([0, 0, 0, 0, 0, 0.01])
    sol = prob.moved("pad", pose).solve({"winding": 10.0})
    vol = volume_force(sol, "pad").moment_Nm[2]
    vw = virtual_work_force(prob, sol, "pad", 5, delta=1e-5, base_pose=pose)
    assert vol > 0
    assert vol == pytest.approx(vw, rel=ROTATED_COULOMB_RTOL)
    assert vol == pytest.approx(maxwell_force(sol, "pad").moment_Nm[2], rel=FORCE_METHODS_RTOL)


def test_volume_force_derivative_along_the_current_is_the_difference_quotient(coarse) -> None:
    """∂F/∂i of the volume form along ∂A/∂i equals the central difference of F(i) (linear
    iron: F is quadratic in i, the difference quotient is exact up to round-off)."""
    p = PadGeometry(pad_mu_r=1000.0, rail_mu_r=1000.0, **coarse)
    prob = MagnetostaticProblem(pad_geometry(p, 0.002), p.mesh_controls())
    current, step = 10.0, 0.5
    sol = prob.solve({"winding": current})
    dF = volume_force(sol, "pad", sol.dflux_dcurrent_solution("winding")).force_N[1]
    up, down = (volume_force(prob.solve({"winding": current + s}), "pad").force_N[1]
                for s in (step, -step))
    assert dF < 0
    assert dF == pytest.approx((up - down) / (2 * step), rel=DERIVATIVE_RTOL)
