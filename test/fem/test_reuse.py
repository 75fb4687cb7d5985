"""The in-the-loop speed-ups change results only within their stated tolerances.

- Tangent solves (inductance, ∂A/∂i) by conjugate gradients preconditioned with Newton's last
  factor instead of a fresh factorisation: L_inc and ∂ψ/∂y within CG_RTOL of the factorised
  ones.
- Force and its current derivative from one pass over the enclosure: the same numbers as two
  maxwell_force calls (round-off).
- Identical-pad reuse: 10 pads with one current and pose cost one solve per step.
- Warm remesh: a new mesh of the same topology starts from the latest solution and factor:
  within WARM_RTOL of the cold start.
- Mesh deformation over a wider gap range (remesh_fraction 1.5 instead of 0.25): force within
  DEFORM_FORCE_RTOL, ψ and L_inc within DEFORM_FLUX_RTOL of cold solves on a fresh mesh at the
  exact gap, and of the 0.25 configuration.
Paper-resolution mesh (about 1600 cells), so the whole module runs in seconds.
"""
from __future__ import annotations

import numpy as np
import pytest

from fem_helpers import assert_models_agree_along
from magbrake_sim.fem import (
    MagnetostaticProblem,
    PadGeometry,
    air_gap_m,
    maxwell_force,
    pad_geometry,
)
from magbrake_sim.fem.models import FemModel
from magbrake_sim.fem.post import maxwell_force_and_derivative

PAPER = dict(min_size_m=0.01, max_size_m=0.06, growth_rate=3.0)
CG_RTOL = 1e-8  # L_inc, ∂ψ/∂y: CG (residual TANGENT_CG_RTOL = 1e-6; measured 2e-9) vs factorised
DEFORM_FORCE_RTOL = 0.02  # deformed vs remeshed: the force's mesh error at this resolution
DEFORM_FLUX_RTOL = 2e-3
WARM_RTOL = 1e-4  # warm vs cold remesh: both converged to the Newton tolerance 2.5e-6


@pytest.fixture(scope="module")
def paper_pad() -> PadGeometry:
    return PadGeometry(**PAPER)


def _quantities(sol):
    F, dF = maxwell_force_and_derivative(sol, "pad", sol.dflux_dcurrent_solution("winding"))
    return np.array([F.force_N[1], sol.flux_linkage_Wb("winding"),
                     sol.incremental_inductance_H()["winding"]["winding"], dF.force_N[1]])


def test_preconditioned_tangent_solves_match_factorised(paper_pad) -> None:
    prob = MagnetostaticProblem(pad_geometry(paper_pad, 0.002), paper_pad.mesh_controls())
    first = prob.solve({"winding": 8.0}, precondition_tangent=False)
    # the next step's solve, warm and chord-started from the previous factor
    moved = prob.moved("pad", [0, 2e-4, 0, 0, 0, 0])
    cg = moved.solve({"winding": 8.5}, a0=first.a, reuse=first.tangent_factor())
    assert cg._factor is None and cg._precond is not None  # the chord converged
    exact = moved.solve({"winding": 8.5}, a0=first.a, reuse=first.tangent_factor(),
                        precondition_tangent=False)
    q_cg, q_exact = _quantities(cg), _quantities(exact)
    assert cg.stats.get("tangent_cg") == 1  # one CG solve served both L and ∂A/∂i
    assert exact._factor is not None  # the reference factorised K_t
    np.testing.assert_allclose(q_cg, q_exact, rtol=CG_RTOL)


def test_force_and_derivative_in_one_pass_equal_two_calls(paper_pad) -> None:
    prob = MagnetostaticProblem(pad_geometry(paper_pad, 0.002), paper_pad.mesh_controls())
    sol = prob.moved("pad", [0, 1e-4, 0, 0, 0, 0]).solve({"winding": 8.0})
    d = sol.dflux_dcurrent_solution("winding")
    F, dF = maxwell_force_and_derivative(sol, "pad", d)
    F2, dF2 = maxwell_force(sol, "pad"), maxwell_force(sol, "pad", d_edges=d)
    for a, b in ((F, F2), (dF, dF2)):
        np.testing.assert_allclose(a.force_N, b.force_N, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(a.moment_Nm, b.moment_Nm, rtol=1e-12, atol=1e-9)


def test_identical_pads_one_solve_per_step_and_wide_deformation(paper_pad) -> None:
    gaps = [1e-4, 1.6e-4, 2.2e-4, 2.5e-4]  # all within 150 % of the contact gap's mesh
    currents = [5.3, 6.5, 7.2, 7.0]
    wide, narrow = FemModel(10, paper_pad, remesh_fraction=1.5), FemModel(10, paper_pad)
    pose = np.zeros((10, 6))
    for y, i in zip(gaps, currents, strict=True):
        pose[:, 1] = y
        a = wide.evaluate(np.full(10, i), pose)
        b = narrow.evaluate(np.full(10, i), pose)
        assert a.stats["unique_solves"] == 1 and b.stats["unique_solves"] == 1
        assert np.all(a.force_N == a.force_N[0])
        assert np.all(a.flux_linkage_Wb == a.flux_linkage_Wb[0])
        cold = MagnetostaticProblem(pad_geometry(paper_pad, air_gap_m(paper_pad, y)),
                                    paper_pad.mesh_controls()).solve(
            {"winding": i}, precondition_tangent=False)
        ref = np.array([maxwell_force(cold, "pad").force_N[1], cold.flux_linkage_Wb("winding"),
                        cold.incremental_inductance_H()["winding"]["winding"]])
        for st in (a, b):
            got = np.array([st.force_N[0, 1], st.flux_linkage_Wb[0],
                            st.incremental_inductance_H[0]])
            assert abs(got[0] / ref[0] - 1) < DEFORM_FORCE_RTOL
            np.testing.assert_allclose(got[1:], ref[1:], rtol=DEFORM_FLUX_RTOL)
        assert abs(a.force_N[0, 1] / b.force_N[0, 1] - 1) < DEFORM_FORCE_RTOL
        np.testing.assert_allclose(a.flux_linkage_Wb[0], b.flux_linkage_Wb[0],
                                   rtol=DEFORM_FLUX_RTOL)
    assert wide.stats["solves"] == len(gaps) and wide.stats["remeshes"] == 1
    assert narrow.stats["remeshes"] > 1


def test_warm_remesh_matches_cold_remesh(paper_pad) -> None:
    """A remesh at a new gap has the same grid shape here: starting it from the previous
    mesh's solution and factor changes results only within the Newton tolerance."""
    gaps, currents = [1e-4, 2e-4, 4e-4], [5.3, 7.0, 6.0]
    warm, cold = FemModel(10, paper_pad), FemModel(10, paper_pad, warm_remesh=False)
    pose = np.zeros((10, 6))
    for y, i in zip(gaps, currents, strict=True):
        pose[:, 1] = y
        a, b = warm.evaluate(np.full(10, i), pose), cold.evaluate(np.full(10, i), pose)
        np.testing.assert_allclose(a.force_N[0, 1], b.force_N[0, 1], rtol=WARM_RTOL)
        np.testing.assert_allclose(a.flux_linkage_Wb[0], b.flux_linkage_Wb[0], rtol=WARM_RTOL)
        np.testing.assert_allclose(a.incremental_inductance_H[0], b.incremental_inductance_H[0],
                                   rtol=WARM_RTOL)
    assert warm.stats["remeshes"] == cold.stats["remeshes"] == 3
    assert warm.stats["warm_remeshes"] == 2
    assert warm.stats["newton_iterations"] < cold.stats["newton_iterations"]


def test_enclosure_curls_of_rigid_cells_are_reused_exactly(paper_pad) -> None:
    """A moved problem takes the enclosure's face curls of the cells that translate rigidly
    (or stay) from its reference problem: the same force, moment and derivative as computing
    every face cell afresh on the moved mesh (round-off)."""
    prob = MagnetostaticProblem(pad_geometry(paper_pad, 0.002), paper_pad.mesh_controls())
    for pose in ([0, 3e-4, 0, 0, 0, 0], [0, -4e-4, 0, 0, 0, 0]):
        moved = prob.moved("pad", pose)
        assert moved.reference_problem is prob and 0 < moved.changed_cells.size
        sol = moved.solve({"winding": 8.0})
        d = sol.dflux_dcurrent_solution("winding")
        reused = maxwell_force_and_derivative(sol, "pad", d)
        moved.__dict__.pop("_enclosure_faces")
        moved.reference_problem = None  # every face cell's curls from the moved nodes
        fresh = maxwell_force_and_derivative(sol, "pad", d)
        for a, b in zip(reused, fresh, strict=True):
            np.testing.assert_allclose(a.force_N, b.force_N, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(a.moment_Nm, b.moment_Nm, rtol=1e-12, atol=1e-9)


STEP_REUSE_VALUE_RTOL = 1e-7  # ψ, F, W': second order in Δi/i ≤ 1e-5, plus Newton's noise
STEP_REUSE_DERIVATIVE_RTOL = 3e-5  # L_inc, ∂ψ/∂y: first order in Δi/i ≤ 1e-5 (measured 1.5e-5)


def test_step_reuse_in_contact_matches_solving_every_step(paper_pad) -> None:
    """In contact (the same residual air gap) with the current drifting by less
    than step_reuse_rtol = 1e-5: the first-order update of the last solve against solving
    at every step."""
    reuse, solve = FemModel(10, paper_pad), FemModel(10, paper_pad, step_reuse_rtol=0.0)
    pose = np.zeros((10, 6))
    for k, gap in enumerate([-4e-6, -3e-6, -2e-6, -1e-6]):  # penetration: y < 0
        pose[:, 1] = gap
        i = 4.1827 * (1 + 3e-6 * k)  # heating: the current drifts slowly
        a, b = reuse.evaluate(np.full(10, i), pose), solve.evaluate(np.full(10, i), pose)
        for name in ("flux_linkage_Wb", "coenergy_J", "energy_J"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name),
                                       rtol=STEP_REUSE_VALUE_RTOL)
        np.testing.assert_allclose(a.force_N[:, 1], b.force_N[:, 1], rtol=STEP_REUSE_VALUE_RTOL)
        np.testing.assert_allclose(a.incremental_inductance_H, b.incremental_inductance_H,
                                   rtol=STEP_REUSE_DERIVATIVE_RTOL)
        np.testing.assert_allclose(a.dflux_dpose[:, 1], b.dflux_dpose[:, 1],
                                   rtol=STEP_REUSE_DERIVATIVE_RTOL)
    assert reuse.stats["solves"] == 1 and reuse.stats["step_reuses"] == 3
    assert solve.stats["solves"] == 4
    # a current change beyond the bound, or another pose, is solved
    pose[:, 1] = 2e-4
    reuse.evaluate(np.full(10, 4.1827), pose)
    assert reuse.stats["solves"] == 2


def test_predictor_chord_refresh_and_cg_starts_stay_within_newton_tolerance(paper_pad) -> None:
    """Along a smooth opening (the gap and current of a detachment's tail) Newton starts
    from the secant extrapolation of the last two solves, stale chord factors are refreshed
    and CG starts from the last ∂A/∂i: results within WARM_RTOL of a model that solves each
    step from the plain warm start, with fewer residual evaluations."""
    gaps = np.linspace(6e-3, 7e-3, 6)
    currents = np.linspace(4.24, 4.20, 6)
    fast = FemModel(10, paper_pad, step_reuse_rtol=0.0)
    plain = FemModel(10, paper_pad, step_reuse_rtol=0.0, predictor=False)
    assert_models_agree_along(fast, plain, gaps, currents, WARM_RTOL)
    assert fast.stats["residual_evaluations"] < plain.stats["residual_evaluations"]


def test_translated_sources_and_remesh_topology_are_shared_exactly(paper_pad) -> None:
    """A pad translated by mesh deformation keeps the reference's coil sources (its coil
    cells move rigidly): equal to recomputing them (round-off). A remesh at another gap with
    the same grid shape, cell materials and Dirichlet edges keeps the gauge, pattern and
    ordering: the same solution as building them afresh (round-off)."""
    from magbrake_sim.fem.mesh import build_mesh

    prob = MagnetostaticProblem(pad_geometry(paper_pad, 0.002), paper_pad.mesh_controls())
    moved = prob.moved("pad", [0, 3e-4, 0, 0, 0, 0])
    assert moved.source_unit is prob.source_unit
    shared = dict(moved.source_unit)
    moved._sources()
    np.testing.assert_allclose(moved.source_unit["winding"], shared["winding"], rtol=0,
                               atol=1e-12 * np.abs(shared["winding"]).max())
    half = paper_pad.replace(symmetry="half")  # pitch keeps the z = 0 plane only
    half_prob = MagnetostaticProblem(pad_geometry(half, 0.002), half.mesh_controls())
    rotated = half_prob.moved("pad", [0, 0, 0, 0, 0, 1e-3])
    assert rotated.source_unit is not half_prob.source_unit  # a rotation recomputes them

    geo = pad_geometry(paper_pad, 0.0025)
    mesh = build_mesh(geo, paper_pad.mesh_controls())
    topo = prob.shared.for_mesh(mesh, prob.mesh)
    assert topo is not None and topo.pattern is prob.pattern
    a = MagnetostaticProblem(geo, paper_pad.mesh_controls(), mesh=mesh, shared=topo)
    b = MagnetostaticProblem(geo, paper_pad.mesh_controls())
    qa, qb = _quantities(a.solve({"winding": 8.0})), _quantities(b.solve({"winding": 8.0}))
    np.testing.assert_allclose(qa, qb, rtol=1e-10)


def test_round_off_in_the_pose_keeps_the_quarter_model(paper_pad) -> None:
    """The mechanics leaves 1e-30 m / rad of round-off in x, z and the angles: below
    SYMMETRY_SNAP they are zero, so the quarter model answers (not the 4x larger full one),
    with the zero pose's results."""
    from magbrake_sim.fem.models import SYMMETRY_SNAP

    exact, noisy = FemModel(1, paper_pad), FemModel(1, paper_pad)
    pose = np.array([[0.0, 3e-4, 0.0, 0.0, 0.0, 0.0]])
    off = pose + np.array([[1.5e-30, 0.0, 4.6e-31, 4.1e-31, -1.3e-30, -8.1e-31]])
    assert np.all(np.abs(off - pose) < SYMMETRY_SNAP)
    a, b = exact.evaluate([8.0], pose), noisy.evaluate([8.0], off)
    assert list(noisy._problems) == [("quarter", air_gap_m(paper_pad, 3e-4))]
    np.testing.assert_array_equal(a.force_N, b.force_N)
    np.testing.assert_array_equal(a.flux_linkage_Wb, b.flux_linkage_Wb)


CG_WINDOW_RTOL = 1e-6  # L_inc, ∂ψ/∂y: CG at TANGENT_CG_RTOL vs 1e-10 (measured 3e-8 here, 2e-7
# on the real 1 ms window of benchmarks/results_fem.md)


def test_tangent_cg_tolerance_along_an_opening(paper_pad) -> None:
    """Along a detachment's opening (stale chord factors precondition the CG, from the
    extrapolated ∂A/∂i of the last two steps): L_inc and ∂ψ/∂y at the default CG tolerance
    against a CG run ten thousand times tighter, within CG_WINDOW_RTOL (ψ, F, W' unchanged)."""
    from magbrake_sim.fem.solver import TANGENT_CG_RTOL

    gaps = np.concatenate([np.full(3, 1e-4), np.linspace(2e-4, 2.2e-3, 8)])
    currents = 4.18 + 3.0 * np.sin(np.linspace(0.0, 2.0, gaps.size))
    default, tight = FemModel(10, paper_pad), FemModel(10, paper_pad, tangent_cg_rtol=1e-10)
    assert TANGENT_CG_RTOL >= 1e-6
    assert_models_agree_along(default, tight, gaps, currents, CG_WINDOW_RTOL)
