"""Local refinement (fem/refine.py): the constraints of hanging edges and nodes, the
constrained system, and solves on a locally refined mesh against uniform refinement."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse as sp

from magbrake_sim.cli import main
from magbrake_sim.errors import ConfigError
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, pad_geometry
from magbrake_sim.fem.element import CellBasis
from magbrake_sim.fem.io import load_geometry_file
from magbrake_sim.fem.mesh import HexMesh, RefineRegion, build_mesh
from magbrake_sim.fem.post import body_forces, maxwell_force_and_derivative, virtual_work_force
from magbrake_sim.fem.refine import RefinedMesh, refine_mesh
from magbrake_sim.fem.solver import factorize

GAP_M = 0.001
CURRENT_A = 10.0
# the air gap and the iron cells on either side of it, across the whole model
GAP_REGION = RefineRegion((-1.0, -0.005, -1.0), (1.0, GAP_M + 0.005, 1.0), 1)
ROUND_OFF = 1e-12
SAME_SOLUTION = 1e-9  # relative: two solves of one discrete problem (Newton rtol 2.5e-6)


@pytest.fixture(scope="module")
def pad():
    # the in-loop ("paper") pad mesh: one cell across the 1 mm gap, quick to solve
    p = PadGeometry(min_size_m=0.01, max_size_m=0.06, growth_rate=3.0)
    return pad_geometry(p, GAP_M), p.mesh_controls()


@pytest.fixture(scope="module")
def two_levels(pad) -> RefinedMesh:
    """The gap refined twice around the pole of the quarter model (hanging edges and nodes
    at two levels, chains of constraints at the balance's transitions)."""
    geo, controls = pad
    base = build_mesh(geo, controls)
    return refine_mesh(base, [RefineRegion((-0.03, 0.0, -0.01), (0.03, GAP_M, 0.02), 2)])


def _edge_integrals(mesh, field) -> np.ndarray:
    """Line integrals of ``field(points) -> (m, 3)`` along every edge, for fields whose
    component along an edge is constant along it (midpoint rule exact)."""
    en = mesh.edge_nodes()
    start, end = mesh.nodes[en[:, 0]], mesh.nodes[en[:, 1]]
    return np.einsum("ei,ei->e", field(0.5 * (start + end)), end - start)


def test_the_structured_mesh_stays_the_default(pad):
    """No refine regions: build_mesh gives the structured HexMesh and the mesh's cache key is
    the four size controls (the shipped maps' keys do not change)."""
    geo, controls = pad
    assert controls.refine == () and type(build_mesh(geo, controls)) is HexMesh
    assert controls.key() == (controls.min_size_m, controls.max_size_m, controls.growth_rate,
                              controls.min_cells_per_interval)
    refined = replace(controls, refine=(GAP_REGION,))
    assert isinstance(build_mesh(geo, refined), RefinedMesh)
    assert refined.key() != controls.key()


def test_nothing_refined_is_the_structured_mesh(pad):
    geo, controls = pad
    base = build_mesh(geo, controls)
    mesh = refine_mesh(base, [])
    assert np.array_equal(mesh.cell_edges(), base.cell_edges())
    assert np.array_equal(mesh.cell_nodes(), base.cell_nodes())
    assert np.array_equal(mesh.edge_nodes(), base.edge_nodes())
    assert np.array_equal(mesh.dirichlet_edges, base.dirichlet_edges)
    assert np.array_equal(mesh.nodes, base.nodes)
    assert (mesh.constraint != sp.identity(base.n_edges)).nnz == 0
    # the constrained system (Qᵀ K Q, Qᵀ f) is the structured one: same unknowns, same matrix
    structured = MagnetostaticProblem(geo, controls, mesh=base)
    constrained = MagnetostaticProblem(geo, controls, mesh=mesh)
    assert constrained.dofs == structured.dofs
    K0 = structured.pattern.csr(structured.linear_tangent_data())
    K1 = constrained._reduce_matrix(constrained.pattern.csr(constrained.linear_tangent_data()))
    assert abs(K1 - K0).max() <= ROUND_OFF * abs(K0).max()
    assert np.allclose(constrained.source_unit["winding"], structured.source_unit["winding"],
                       rtol=0, atol=ROUND_OFF * np.abs(structured.source_unit["winding"]).max())


def test_hanging_edges_carry_the_coarse_field(two_levels):
    """P reproduces the edge integrals of the fields the lowest-order space contains (each
    component constant along its axis, linear across) exactly on every hanging edge."""
    mesh = two_levels
    hanging = np.setdiff1d(np.arange(mesh.n_edges), mesh.true_edges)
    assert hanging.size > 1000 and np.bincount(mesh.level).size == 3
    rng = np.random.default_rng(3)
    c, M = rng.normal(size=3), rng.normal(size=(3, 3))
    np.fill_diagonal(M, 0.0)  # A_d independent of x_d
    exact = _edge_integrals(mesh, lambda x: c + x @ M.T)
    rebuilt = mesh.constraint @ exact[mesh.true_edges]
    assert np.max(np.abs(rebuilt - exact)) <= ROUND_OFF * np.max(np.abs(exact))
    # the rows of the half edges and of the face-middle edges are the 1/2 and 1/4 weights
    weights = np.unique(np.round(mesh.constraint[hanging].data, 12))
    assert {0.5, 0.25} <= set(weights)


def test_hanging_nodes_are_trilinear(two_levels):
    mesh = two_levels
    assert mesh.true_nodes.size < len(mesh.nodes)
    phi = 1.0 + mesh.nodes @ np.array([3.0, -2.0, 5.0]) + 7.0 * mesh.nodes[:, 0] * mesh.nodes[:, 1]
    rebuilt = mesh.node_constraint @ phi[mesh.true_nodes]
    assert np.max(np.abs(rebuilt - phi)) <= ROUND_OFF * np.max(np.abs(phi))


def test_gradients_are_in_the_kernel(two_levels):
    """The discrete gradient of a conforming nodal function is a conforming edge field
    (P G_true φ = G P_n φ) and curl-free: the auxiliary-space preconditioner's null space."""
    mesh = two_levels
    en = mesh.edge_nodes()
    n = len(mesh.nodes)
    G = sp.csr_matrix((np.tile([-1.0, 1.0], len(en)), (np.repeat(np.arange(len(en)), 2),
                                                       en.ravel())), shape=(len(en), n))
    phi = np.random.default_rng(4).normal(size=mesh.true_nodes.size)
    fine = G @ (mesh.node_constraint @ phi)  # gradient of the conforming nodal function
    true = fine[mesh.true_edges]  # G_true φ: its values on the true edges
    assert np.max(np.abs(mesh.constraint @ true - fine)) <= ROUND_OFF * np.max(np.abs(fine))
    basis = CellBasis.from_mesh(mesh)
    B = basis.curl(mesh.constraint @ true)
    # against the curl of a field of the same size that is not a gradient
    scale = np.abs(basis.curl(mesh.constraint @ np.random.default_rng(5).normal(
        scale=np.abs(true).max(), size=true.size))).max()
    assert np.max(np.abs(B)) <= ROUND_OFF * scale


def test_neighbours_are_balanced(two_levels):
    mesh = two_levels
    lv = mesh.level[mesh._leaf_field]
    for axis in range(3):
        for shift in (1, -1):
            assert np.max(np.abs(lv - np.roll(lv, shift, axis=axis))[1:-1, 1:-1, 1:-1]) <= 1


@pytest.fixture(scope="module")
def solves(pad):
    geo, controls = pad
    out = {}
    for name, ctrl, sub, backend in (
            ("base", controls, 1, "superlu"),
            ("uniform", controls, 2, "superlu"),
            ("local", replace(controls, refine=(GAP_REGION,)), 1, "superlu"),
            ("local_iterative", replace(controls, refine=(GAP_REGION,)), 1, "iterative")):
        mesh = build_mesh(geo, ctrl, subdivide=sub)
        prob = MagnetostaticProblem(geo, ctrl, mesh=mesh, backend=backend)
        sol = prob.solve({"winding": CURRENT_A})
        out[name] = (prob.dofs, sol.flux_linkage_Wb("winding"),
                     float(body_forces(sol, "volume")["pad"].force_N[1]), sol)
    return out


def test_local_refinement_of_the_gap_against_uniform_refinement(solves):
    """Refining the gap alone gives the uniformly refined mesh's force within 0.1 % (the
    structured base is 0.9 % off) with under a third of its unknowns; ψ, which the whole
    model's field sets, moves at least halfway there."""
    dofs0, psi0, f0, _ = solves["base"]
    dofs_u, psi_u, f_u, _ = solves["uniform"]
    dofs_l, psi_l, f_l, _ = solves["local"]
    assert dofs_l < dofs_u / 3
    assert abs(f_l / f_u - 1) < 1e-3 < abs(f0 / f_u - 1)
    assert abs(psi_l - psi_u) < 0.5 * abs(psi0 - psi_u)


def test_iterative_and_direct_agree_on_a_refined_mesh(solves):
    _, psi_d, f_d, _ = solves["local"]
    dofs_i, psi_i, f_i, sol = solves["local_iterative"]
    assert dofs_i > solves["local"][0]  # ungauged: every true edge off the boundary
    assert abs(psi_i / psi_d - 1) < SAME_SOLUTION
    assert abs(f_i / f_d - 1) < SAME_SOLUTION


def test_surface_stress_on_refined_cells(solves):
    """The pad's enclosure face runs through the refined gap: the surface stress there is
    summed over the finest squares, and it agrees with the uniformly refined mesh's as the
    volume form does (and with its own rail force: action and reaction)."""
    local, uniform = solves["local"][3], solves["uniform"][3]
    f_local = body_forces(local, "mst")
    f_uniform = body_forces(uniform, "mst")["pad"].force_N[1]
    assert abs(f_local["pad"].force_N[1] / f_uniform - 1) < 1e-3
    assert abs(f_local["rail"].force_N[1] / f_local["pad"].force_N[1] + 1) < 1e-3
    compiled, d_compiled = maxwell_force_and_derivative(
        local, "pad", local.dflux_dcurrent_solution("winding"))
    numpy, d_numpy = maxwell_force_and_derivative(
        local, "pad", local.dflux_dcurrent_solution("winding"), compiled=False)
    assert np.allclose(compiled.force_N, numpy.force_N, rtol=ROUND_OFF, atol=1e-9)
    assert d_compiled is not None and d_numpy is not None
    assert np.allclose(d_compiled.force_N, d_numpy.force_N, rtol=ROUND_OFF, atol=1e-9)


def test_virtual_work_on_a_refined_mesh(solves):
    """Moving the pad deforms the refined mesh (hanging nodes move with the trilinear motion
    weights): the virtual work of the co-energy is the weighted-volume force, as on a
    structured mesh."""
    _, _, f_volume, sol = solves["local"]
    f_vw = virtual_work_force(sol.problem, sol, "pad", 1, 1e-6)
    assert abs(f_vw / f_volume - 1) < 1e-5


def test_refine_from_the_geometry_file_and_the_command_line(tmp_path, capsys):
    path = tmp_path / "pad.yaml"
    path.write_text(
        f"pad: {{gap_m: {GAP_M}, current_A: {CURRENT_A}, min_size_m: 0.01, max_size_m: 0.06,"
        f" growth_rate: 3.0}}\nmesh: {{refine: [{{lo: [-1, -0.005, -1], hi: [1, 0.006, 1], "
        f"levels: 1}}]}}\n")
    spec = load_geometry_file(path)
    assert spec.controls.refine == (RefineRegion((-1, -0.005, -1), (1, 0.006, 1), 1),)
    assert main(["fem", "solve", str(path), "--mesh-only", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    plain = tmp_path / "plain.yaml"
    plain.write_text(path.read_text().split("mesh:")[0])
    assert main(["fem", "solve", str(plain), "--json", "--mesh-only",
                 "--refine=-1,-0.005,-1,1,0.006,1:1"]) == 0
    assert json.loads(capsys.readouterr().out)["cells"] == report["cells"] > 1600
    bad = tmp_path / "bad.yaml"
    bad.write_text(path.read_text().replace("levels: 1", "levels: 9"))
    with pytest.raises(ConfigError, match=r"bad.yaml: mesh.refine\[0\]: .*levels"):
        load_geometry_file(bad)


def test_direct_factor_of_a_refined_mesh_stays_sparse():
    """The nested dissection of a refined mesh splits at planes that cut no brick: on the
    maps' pad mesh with the gap under the poles refined, the factor's fill stays within
    ``fill_ratio`` of the structured mesh's per unknown (planes through bricks do not
    separate and fill in far more)."""
    fill_ratio = 1.5
    p = PadGeometry()
    geo = pad_geometry(p, GAP_M)
    half, wp, slot = p.pad_length_m / 2, p.pole_width_m, p.slot_width_m
    poles = RefineRegion((-half - 0.005, 0.0, slot / 2 - 0.005),
                         (half + 0.005, GAP_M, slot / 2 + wp + 0.005), 1)
    fills = []
    for controls in (p.mesh_controls(), replace(p.mesh_controls(), refine=(poles,))):
        prob = MagnetostaticProblem(geo, controls)
        K = prob.tangent_matrix(prob.residual_function(prob.rhs({}))(np.zeros(prob.dofs))[2])
        fills.append(factorize(K, "superlu").fill / prob.dofs)
    assert fills[1] < fill_ratio * fills[0]


def test_a_refinement_too_large_is_refused_before_it_is_built(pad):
    geo, controls = pad
    huge = replace(controls, refine=(RefineRegion((-1, -1, -1), (1, 1, 1), 4),),
                   memory_fraction=0.01)
    with pytest.raises(ConfigError, match=r"6553600 cells \(10x20x8, refined locally\).*"
                                          r"memory_fraction"):
        build_mesh(geo, huge)
