"""The compiled cell loops (fem/cell_kernels.py) against the numpy forms they replace.

They are exact rewrites: the same sums in another order, so every comparison is at round-off
(ROUND_OFF, relative to the quantity's scale). Whole solves and the in-loop model amplify
round-off by the conditioning of the Newton iterates: SOLVE_RTOL.
Paper-resolution mesh (about 1600 cells), saturating iron, a stretched (moved) mesh.
"""
from __future__ import annotations

import numpy as np
import pytest

from fem_helpers import assert_models_agree_along
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, maxwell_force, pad_geometry
from magbrake_sim.fem.element import gauss_points, physical_curls, physical_curls_reference
from magbrake_sim.fem.models import FemModel

PAPER = dict(min_size_m=0.01, max_size_m=0.06, growth_rate=3.0)
ROUND_OFF = 1e-12
SOLVE_RTOL = 1e-9  # measured 6e-11 (solution), 2e-10 (window of FemModel steps)
CURRENT_A = 40.0  # saturates the pole shoes


@pytest.fixture(scope="module")
def problems():
    p = PadGeometry(**PAPER)
    prob = MagnetostaticProblem(pad_geometry(p, 0.002), p.mesh_controls())
    return p, prob, prob.moved("pad", [0, 4e-4, 0, 0, 0, 0])


def _max_rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def test_curls_of_stretched_cells_and_face_points_equal_numpy(problems) -> None:
    _, _, moved = problems
    corners = moved.mesh.nodes[moved.mesh.cell_nodes()[moved.changed_cells]]
    face_points = np.array([[1.0, 0.2, 0.7], [1.0, 0.8, 0.3], [0.0, 0.5, 0.5]])
    for points in (gauss_points()[0], face_points):
        curls, det = physical_curls(corners, points)
        curls_ref, det_ref = physical_curls_reference(corners, points)
        assert _max_rel(curls, curls_ref) < ROUND_OFF
        assert _max_rel(det, det_ref) < ROUND_OFF


def test_inverted_cells_are_refused_by_the_compiled_curls(problems) -> None:
    from magbrake_sim.errors import ModelError

    _, prob, _ = problems
    corners = prob.mesh.nodes[prob.mesh.cell_nodes()[:3]].copy()
    corners[1] = corners[1][::-1]  # mirrored corner order: det J < 0
    with pytest.raises(ModelError, match="inverted"):
        physical_curls(corners, gauss_points()[0])


@pytest.mark.parametrize("which", ["reference", "moved"])
def test_residual_energy_and_tangent_equal_numpy(problems, which) -> None:
    """At a saturated state and at a random one: R, Π, the fields and K_t of the compiled
    split (K_lin a + saturating cells; a moved mesh's K_lin from its reference's unchanged
    cells) equal the numpy forms over every cell."""
    _, prob, moved = problems
    problem = prob if which == "reference" else moved
    f = problem.rhs({"winding": CURRENT_A})
    saturated = problem.solve({"winding": CURRENT_A}, compiled=False).a
    rng = np.random.default_rng(5)
    for a in (saturated, saturated * rng.uniform(0.5, 1.5, saturated.size)):
        R_c, e_c, state_c = problem.residual_function(f, compiled=True)(a)
        R_r, e_r, state_r = problem.residual_function(f, compiled=False)(a)
        K_r = problem.tangent_matrix(state_r, compiled=False)
        # the residual's scale: its largest terms, |K| |a| (they cancel to R)
        assert np.max(np.abs(R_c - R_r)) < ROUND_OFF * np.max(abs(K_r) @ np.abs(a))
        assert abs(e_c - e_r) < ROUND_OFF * (abs(e_r) + float(np.abs(f) @ np.abs(a)))
        for got, ref in zip(state_c, state_r, strict=True):
            assert _max_rel(got, ref) < ROUND_OFF
        K_c = problem.tangent_matrix(state_c, compiled=True)
        assert np.max(np.abs((K_c - K_r).data)) < ROUND_OFF * np.max(np.abs(K_r.data))
    assert np.any(state_r[2] != 0.0)  # the saturating law's extra term was exercised


def test_compiled_solve_equals_numpy_solve(problems) -> None:
    _, _, moved = problems
    c = moved.solve({"winding": CURRENT_A})
    r = moved.solve({"winding": CURRENT_A}, compiled=False)
    assert c.newton.iterations == r.newton.iterations
    assert _max_rel(c.a, r.a) < SOLVE_RTOL
    for q in (lambda s: maxwell_force(s, "pad").force_N[1], lambda s: s.flux_linkage_Wb("winding"),
              lambda s: s.incremental_inductance_H()["winding"]["winding"],
              lambda s: s.coenergy_J(), lambda s: s.energy_J()):
        assert q(c) == pytest.approx(q(r), rel=SOLVE_RTOL)


def test_linear_iron_compiled_equals_numpy() -> None:
    """Every cell linear: K_lin is the whole tangent (no saturating cells)."""
    p = PadGeometry(pad_mu_r=1000.0, rail_mu_r=1000.0, **PAPER)
    prob = MagnetostaticProblem(pad_geometry(p, 0.001), p.mesh_controls())
    assert prob.law.is_linear and prob.law.nonlinear_cells.size == 0
    c, r = prob.solve({"winding": 5.0}), prob.solve({"winding": 5.0}, compiled=False)
    assert _max_rel(c.a, r.a) < SOLVE_RTOL
    assert c.flux_linkage_Wb("winding") == pytest.approx(r.flux_linkage_Wb("winding"),
                                                         rel=SOLVE_RTOL)


def test_in_loop_model_compiled_equals_numpy(problems) -> None:
    """FemModel along a short opening (deformed meshes, a remesh, chord and CG reuse): the
    compiled loops give the numpy path's results and take the same Newton steps."""
    p, _, _ = problems
    fast, ref = FemModel(10, p), FemModel(10, p, compiled=False)
    assert_models_agree_along(fast, ref, [1e-4, 1.5e-4, 3e-4, 6e-4], [5.3, 6.8, 7.4, 7.1],
                              SOLVE_RTOL)
    assert fast.stats["newton_iterations"] == ref.stats["newton_iterations"]
    assert fast.stats["remeshes"] == ref.stats["remeshes"] > 1


@pytest.mark.parametrize("symmetry,pose", [("quarter", [0, 3e-4, 0, 0, 0, 0]),
                                           ("half", [0, 3e-4, 0, 0, 0, 2e-3])])
def test_maxwell_stress_sums_equal_numpy(symmetry, pose) -> None:
    """Force, moment and their derivative along ∂A/∂i from the compiled face sums (symmetry
    images as sign/offset maps) equal the numpy path with explicitly mirrored points; the
    half model's pitch gives a non-zero moment and F_x."""
    from magbrake_sim.fem.post import maxwell_force_and_derivative

    p = PadGeometry(**PAPER, symmetry=symmetry)
    prob = MagnetostaticProblem(pad_geometry(p, 0.002), p.mesh_controls())
    sol = prob.moved("pad", pose).solve({"winding": CURRENT_A})
    d = sol.dflux_dcurrent_solution("winding")
    got = maxwell_force_and_derivative(sol, "pad", d)
    ref = maxwell_force_and_derivative(sol, "pad", d, compiled=False)
    for g, r in zip(got, ref, strict=True):
        scale = np.max(np.abs(r.force_N))
        np.testing.assert_allclose(g.force_N, r.force_N, rtol=0, atol=ROUND_OFF * scale)
        np.testing.assert_allclose(g.moment_Nm, r.moment_Nm, rtol=0,
                                   atol=ROUND_OFF * scale * 0.1)  # lever arms below 0.1 m
    assert maxwell_force_and_derivative(sol, "pad")[1] is None
