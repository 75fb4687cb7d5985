"""The iterative backend (CG on the ungauged system, auxiliary-space preconditioner) against
the direct one on a small pad mesh, the ``auto`` choice, and the memory estimate's refusal."""
from __future__ import annotations

import numpy as np
import pytest

from magbrake_sim.errors import ConfigError, ModelError, SolverError
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, build_mesh, pad_geometry
from magbrake_sim.fem import solver as solver_mod
from magbrake_sim.fem.mesh import MeshControls, estimate_memory_bytes
from magbrake_sim.fem.post import maxwell_force
from magbrake_sim.fem.solver import AuxiliarySpace, gauged_dofs

# the paper-like mesh (1600 cells): small enough to solve to round-off in seconds
SMALL = PadGeometry(min_size_m=0.01, max_size_m=0.06, growth_rate=3.0)
TIGHT = 1e-11  # Newton's relative residual here: both solutions are the discrete one to ~1e-11


@pytest.fixture(scope="module")
def pair():
    geo = pad_geometry(SMALL, 0.0015)
    out = {}
    for backend in ("superlu", "iterative"):
        prob = MagnetostaticProblem(geo, SMALL.mesh_controls(), backend=backend)
        out[backend] = prob.solve({"winding": 40.0}, rtol=TIGHT)
    return out


def _rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def test_iterative_solution_equals_direct(pair):
    direct, iterative = pair["superlu"], pair["iterative"]
    assert isinstance(iterative.problem.backend, AuxiliarySpace)
    assert iterative.converged and direct.converged
    # the unknowns differ (every edge against the cotree ones), the field does not
    assert iterative.problem.dofs > direct.problem.dofs == gauged_dofs(direct.problem.mesh)
    assert _rel(iterative.B, direct.B) < 1e-8
    for q in ("energy_J", "coenergy_J"):
        assert abs(getattr(iterative, q)() / getattr(direct, q)() - 1.0) < 1e-8
    assert abs(iterative.flux_linkage_Wb("winding") / direct.flux_linkage_Wb("winding")
               - 1.0) < 1e-8
    f_it = maxwell_force(iterative, "pad").force_N
    f_di = maxwell_force(direct, "pad").force_N
    assert _rel(f_it, f_di) < 1e-8


def test_iterative_tangent_solves_equal_direct(pair):
    """The tangent solves behind L_inc and ∂A/∂i (CG preconditioned by Newton's last
    preconditioner, or the iterative factor itself)."""
    direct, iterative = pair["superlu"], pair["iterative"]
    l_it = iterative.incremental_inductance_H()["winding"]["winding"]
    l_di = direct.incremental_inductance_H()["winding"]["winding"]
    assert abs(l_it / l_di - 1.0) < 1e-6  # both at the tangent solves' rtol (TANGENT_CG_RTOL)


def test_one_linear_solve_equals_direct():
    """One solve of the linear (zero-field) tangent: the same curl A to 1e-8 at the
    iterative solver's tolerance."""
    geo = pad_geometry(SMALL, 0.001)
    fields = []
    for backend in ("superlu", "iterative"):
        prob = MagnetostaticProblem(geo, SMALL.mesh_controls(), backend=backend)
        f = prob.rhs({"winding": 1.0})
        _, _, state = prob.residual_function(f)(np.zeros(prob.dofs))
        a = solver_mod.factorize(prob.tangent_matrix(state), prob.backend).solve(f)
        fields.append(prob.basis.curl(prob._full(a)))
    assert _rel(fields[1], fields[0]) < 1e-8


def test_moved_problem_shares_the_auxiliary_space(pair):
    prob = pair["iterative"].problem
    moved = prob.moved("pad", [0.0, 1e-4, 0.0, 0.0, 0.0, 0.0])
    assert moved.backend is prob.backend and moved.dofs == prob.dofs
    ref = pair["superlu"].problem.moved("pad", [0.0, 1e-4, 0.0, 0.0, 0.0, 0.0])
    s_it, s_di = moved.solve({"winding": 40.0}, rtol=TIGHT), ref.solve({"winding": 40.0},
                                                                        rtol=TIGHT)
    assert abs(s_it.coenergy_J() / s_di.coenergy_J() - 1.0) < 1e-8


def test_auto_picks_by_size(monkeypatch):
    geo = pad_geometry(SMALL, 0.001)
    mesh = build_mesh(geo, SMALL.mesh_controls())
    n = gauged_dofs(mesh)
    monkeypatch.setattr(solver_mod, "AUTO_ITERATIVE_MIN_DOFS", n + 1)
    assert solver_mod.linear_backend("auto", mesh) == "superlu"
    monkeypatch.setattr(solver_mod, "AUTO_ITERATIVE_MIN_DOFS", n)
    assert isinstance(solver_mod.linear_backend("auto", mesh), AuxiliarySpace)


def test_unknown_backend_is_named():
    with pytest.raises(ModelError, match="'cholesky' unknown.*iterative, auto"):
        MagnetostaticProblem(pad_geometry(SMALL, 0.001), SMALL.mesh_controls(),
                             backend="cholesky")


def test_unconverged_cg_raises_solver_error():
    prob = MagnetostaticProblem(pad_geometry(SMALL, 0.001), SMALL.mesh_controls(),
                                backend="iterative")
    prob.backend.max_iterations = 2
    with pytest.raises(SolverError, match="conjugate gradients reached relative residual"):
        prob.solve({"winding": 10.0})


def test_memory_estimate_and_refusal():
    cells = 300_000
    assert estimate_memory_bytes(cells, "iterative") < estimate_memory_bytes(cells, "superlu")
    geo = pad_geometry(SMALL, 0.001)
    tiny = MeshControls(SMALL.min_size_m, SMALL.max_size_m, SMALL.growth_rate,
                        memory_fraction=1e-9)
    with pytest.raises(ConfigError, match="memory_fraction 1e-09.*iterative solver"):
        build_mesh(geo, tiny)
    with pytest.raises(ConfigError, match="with the iterative solver"):
        build_mesh(geo, tiny, backend="iterative")


def test_gradient_part_of_the_right_hand_side_is_removed():
    """A Newton residual carries round-off along the discrete gradients, which CG on the
    singular system cannot reduce: the solve removes it first (here a gradient part as
    large as the source itself), and returns the consistent part's solution."""
    geo = pad_geometry(SMALL, 0.001)
    prob = MagnetostaticProblem(geo, SMALL.mesh_controls(), backend="iterative")
    f = prob.rhs({"winding": 1.0})
    _, _, state = prob.residual_function(f)(np.zeros(prob.dofs))
    factor = solver_mod.factorize(prob.tangent_matrix(state), prob.backend)
    G = prob.backend.gradient
    g = G @ np.random.rand(G.shape[1])
    b = f + g * (np.linalg.norm(f) / np.linalg.norm(g))
    a, a_ref = factor.solve(b), factor.solve(f)
    curl = prob.basis.curl(prob._full(a))
    assert _rel(curl, prob.basis.curl(prob._full(a_ref))) < 1e-8
