"""The nonlinear magnetostatic problem on one mesh: curl ν(|B|) curl A = curl (i τ).

Weak form over the cotree edges: ∫ H(curl A) · curl N dV = Σ_coils i ∫ τ · curl N dV, which
is the stationarity of the convex energy Π(A) = ∫ w(B) dV - Σ i ∫ τ · B dV. Newton uses the
exact tangent; the line search decreases Π.

The solver's residual and tangent split the cells: the linear ones (air, coil, linear iron)
contribute a constant matrix K_lin (assembled once per mesh; a moved mesh recomputes only the
cells its motion changed), so R(a) = f - K_lin a - R_nl(a) and K_t = K_lin + K_nl, with
element vectors and matrices of the saturating cells only (compiled loops,
:mod:`cell_kernels`). B, ν and w are still evaluated in every cell: Π = ∫ w dV - fᵀ a summed
from the positive energy densities stays accurate to round-off, which the line search needs
near convergence (½ aᵀ K_lin a from the matrix carries the cancellation of K_lin a, ~1e-11
relative here, and stalled chord iterations). ``solve(compiled=False)`` runs the numpy forms
over every cell instead (the reference; test/fem/test_kernels.py checks both agree to
round-off).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from .assembly import MaterialLaw, Pattern, assemble_tangent, assemble_vector, scatter_tangent_data
from .cell_kernels import VECTOR_NONLINEAR
from .element import CellBasis
from .geometry import Body, Geometry
from .mesh import HexMesh, MeshControls, build_mesh
from .motion import moved_nodes
from .refine import RefinedMesh, node_weights
from .solver import (
    DEFAULT_RTOL,
    TANGENT_CG_MAX_ITERATIONS,
    TANGENT_CG_RTOL,
    AuxiliarySpace,
    Backend,
    Factor,
    NewtonResult,
    factorize,
    linear_backend,
    newton,
    pcg,
    unknowns,
)

__all__ = ["MagnetostaticProblem", "Solution"]

Mesh = HexMesh | RefinedMesh  # structured, or locally refined (fem/refine.py)


@dataclass
class _Shared:
    """Topology-dependent data shared by every moved copy of a problem."""

    free: np.ndarray
    pattern: Pattern
    law: MaterialLaw
    weights: dict[str, np.ndarray] = field(default_factory=dict)
    # per body: cells whose nodes' weights differ (stretched by a translation), cells with a
    # moving node, cells that move rigidly (every weight 1)
    cell_classes: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=dict)
    # a locally refined mesh: the pattern's edge values from the unknowns (Q; the system is
    # Qᵀ K Q); None: the pattern's free edges are the unknowns
    constraint: sp.csr_matrix | None = None
    constraint_t: sp.csr_matrix | None = None

    def for_mesh(self, mesh: "Mesh", reference: "Mesh") -> "_Shared | None":
        """The gauge, pattern (with its ordering) and material law for another mesh of
        ``reference``'s topology: the same grid shape, cell materials and Dirichlet edges
        (they depend on nothing else); None if it differs. Weights depend on coordinates and
        are not shared."""
        if (mesh.shape == reference.shape and mesh.materials == reference.materials
                and np.array_equal(mesh.cell_material, reference.cell_material)
                and np.array_equal(mesh.dirichlet_edges, reference.dirichlet_edges)):
            return _Shared(self.free, self.pattern, self.law, constraint=self.constraint,
                           constraint_t=self.constraint_t)
        return None


class MagnetostaticProblem:
    """Geometry + mesh + basis + sources. ``moved(body, pose)`` gives the same topology with the
    body displaced; ``solve(currents)`` returns a :class:`Solution`."""

    def __init__(self, geometry: Geometry, controls: MeshControls | None = None, *,
                 mesh: "Mesh | None" = None, backend: Backend = "superlu",
                 shared: _Shared | None = None, pose: dict[str, np.ndarray] | None = None,
                 reference_mesh: "Mesh | None" = None,
                 reference_basis: CellBasis | None = None,
                 changed_cells: np.ndarray | None = None,
                 sources_from: "MagnetostaticProblem | None" = None,
                 reuse_sources: frozenset[str] | None = None) -> None:
        self.geometry = geometry
        self.controls = controls or MeshControls()
        self.mesh = mesh if mesh is not None else build_mesh(geometry, self.controls,
                                                             backend=backend)
        self.reference_mesh = reference_mesh if reference_mesh is not None else self.mesh
        self.backend = linear_backend(backend, self.mesh)
        self.pose = pose or {}
        # the undeformed problem this one was moved from, and the cells the motion changed
        # (stretched or rotated): the others keep the reference's curls (see moved())
        self.reference_problem: MagnetostaticProblem | None = None
        self.changed_cells = changed_cells
        self.copies = 2 ** len(self.mesh.symmetry)
        self.basis = CellBasis.from_mesh(self.mesh, reference_basis, changed_cells)
        if shared is None:
            materials = [geometry.materials[n] for n in self.mesh.materials]
            law = MaterialLaw(materials, self.mesh.cell_material, self.basis.dx.shape[1])
            if isinstance(self.mesh, RefinedMesh):
                free, Q = self.mesh.unknowns(isinstance(self.backend, AuxiliarySpace))
                shared = _Shared(free, Pattern.build(self.basis.dofs, free), law,
                                 constraint=Q, constraint_t=sp.csr_matrix(Q.T))
            else:
                free, order = unknowns(self.mesh, self.backend)
                shared = _Shared(free, Pattern.build(self.basis.dofs, free, order), law)
        self.shared = shared
        self.constraint = shared.constraint
        self.pattern = shared.pattern
        self.law = shared.law
        self.tau: dict[str, np.ndarray]  # per coil
        self.source_unit: dict[str, np.ndarray]
        # coils whose sources are those of ``sources_from`` (every coil when not listed; see
        # moved()); the others are evaluated on this mesh
        self._sources(sources_from, None if sources_from is None else
                      frozenset(c.name for c in geometry.coils) if reuse_sources is None
                      else reuse_sources)

    @property
    def dofs(self) -> int:
        Q = self.constraint
        return self.pattern.n_free if Q is None else int(Q.shape[1])

    # --- hanging-node constraints (a locally refined mesh) -----------------------------------
    def cell_dofs(self, a: np.ndarray) -> np.ndarray:
        """The values of the pattern's free edges (what the cell loops read) from the
        unknowns ``a``: ``a`` itself on a structured mesh, Q a on a refined one."""
        return a if self.constraint is None else self.constraint @ a

    def _reduce(self, v: np.ndarray) -> np.ndarray:
        """A vector over the pattern's free edges as one over the unknowns (Qᵀ v)."""
        Qt = self.shared.constraint_t
        return v if Qt is None else Qt @ v

    def _reduce_matrix(self, K: sp.csr_matrix) -> sp.csr_matrix:
        """A matrix over the pattern's free edges as one over the unknowns (Qᵀ K Q)."""
        Q, Qt = self.constraint, self.shared.constraint_t
        if Q is None or Qt is None:
            return K
        return sp.csr_matrix(Qt @ (K @ Q))

    # --- sources ---------------------------------------------------------------------------
    def _coil_frame(self, coil_body: str | None):
        """Rotation and reference/physical centres of the body a coil moves with."""
        if coil_body is None or coil_body not in self.pose:
            return np.eye(3), np.zeros(3), np.zeros(3)
        from .motion import rotation_matrix
        body = self.body(coil_body)
        c = self.geometry.reference_point(body)
        p = self.pose[coil_body]
        return rotation_matrix(*p[3:]), c, c + p[:3]

    def _sources(self, sources_from: "MagnetostaticProblem | None" = None,
                 reuse: frozenset[str] | None = None) -> None:
        if sources_from is not None and reuse is not None and reuse >= {
                c.name for c in self.geometry.coils}:
            self.tau, self.source_unit = sources_from.tau, sources_from.source_unit
            return
        self.tau = {}
        self.source_unit = {}
        for coil in self.geometry.coils:
            if sources_from is not None and reuse is not None and coil.name in reuse:
                self.tau[coil.name] = sources_from.tau[coil.name]
                self.source_unit[coil.name] = sources_from.source_unit[coil.name]
                continue
            R, c_ref, c_now = self._coil_frame(coil.body)
            # τ moves rigidly with its body: evaluate at the point's reference position
            ref_pts = (self.basis.points - c_now) @ R + c_ref
            tau = coil.turn_density(ref_pts) @ R.T
            self.tau[coil.name] = tau
            self.source_unit[coil.name] = self._reduce(
                self.pattern.vector(assemble_vector(self.basis, tau), self.basis.dofs))

    def body(self, name: str) -> Body:
        for b in self.geometry.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    # --- motion ----------------------------------------------------------------------------
    def moved(self, body_name: str, pose) -> "MagnetostaticProblem":
        """Same topology with ``body_name`` moved by the small pose (dx, dy, dz, α, β, γ)
        relative to this problem's reference mesh."""
        body = self.body(body_name)
        if body_name not in self.shared.weights:
            self.shared.weights[body_name] = node_weights(self.reference_mesh, self.geometry,
                                                          body)
        centre = self.geometry.reference_point(body)
        pose = np.asarray(pose, float)
        weights = self.shared.weights[body_name]
        nodes = moved_nodes(self.reference_mesh, weights, pose, centre)
        # a translation leaves the cells that move rigidly (all weights 1) or not at all
        # (all 0) with their reference curls; only the stretched ones are recomputed
        if body_name not in self.shared.cell_classes:
            w_cells = weights[self.reference_mesh.cell_nodes()]
            self.shared.cell_classes[body_name] = (
                np.any(w_cells != w_cells[:, :1], axis=1), np.any(w_cells > 0, axis=1),
                np.all(w_cells == 1.0, axis=1))
        stretched, moving, rigid = self.shared.cell_classes[body_name]
        rotated = bool(np.any(pose[3:]))
        changed = np.nonzero(stretched | moving if rotated else stretched)[0]
        base = self if self.mesh is self.reference_mesh else None
        # Sources kept from the reference mesh, coil by coil. A coil of the moving body: under
        # a translation, when every cell where τ ≠ 0 moves rigidly (τ is evaluated at the
        # points' reference positions and the curls there are equal). Any other coil stays
        # put: its source ∫ τ · curl N dV = ∫ (J / i) · N dV is an integral over its winding,
        # unchanged while no winding cell moves. Evaluating τ on the deformed cells of its
        # hole instead would carry the ends of τ's region (mesh planes, tilted where the
        # motion ramps) along with the body: spurious currents on those ends.
        reuse = frozenset() if base is None else frozenset(
            c.name for c in self.geometry.coils
            if (c.body == body_name and not rotated
                and not np.any(base._coil_cells(c.name) & ~rigid))
            or (c.body != body_name and not np.any(base._winding_cells(c.name) & moving)))
        out = MagnetostaticProblem(self.geometry, self.controls,
                                   mesh=self.reference_mesh.with_nodes(nodes),
                                   backend=self.backend, shared=self.shared,
                                   pose={body_name: pose},
                                   reference_mesh=self.reference_mesh,
                                   reference_basis=None if base is None else base.basis,
                                   changed_cells=changed,
                                   sources_from=base, reuse_sources=reuse)
        out.reference_problem = base
        return out

    def _coil_cells(self, coil: str) -> np.ndarray:
        """Cells where the coil's turn density is non-zero (bool, (ne,))."""
        cache = self.__dict__.setdefault("_coil_cell_cache", {})
        if coil not in cache:
            cache[coil] = np.any(self.tau[coil] != 0.0, axis=(1, 2))
        return cache[coil]

    def _winding_cells(self, coil: str) -> np.ndarray:
        """Cells of this mesh inside the coil's winding (where J ≠ 0; bool, (ne,))."""
        cache = self.__dict__.setdefault("_winding_cell_cache", {})
        if coil not in cache:
            c = next(c for c in self.geometry.coils if c.name == coil)
            centres = self.basis.corners.mean(axis=1)
            cache[coil] = np.any([np.all((centres > lo) & (centres < hi), axis=1)
                                  for lo, hi in c.side_boxes()], axis=0)
        return cache[coil]

    # --- the linear cells' constant tangent ------------------------------------------------
    def _scatter_linear(self, cells: np.ndarray, data: np.ndarray) -> np.ndarray:
        nu = self.law.nu_const  # (ne, q): the linear cells' constant ν
        return scatter_tangent_data(self.basis, self.pattern, cells, nu, np.zeros_like(nu),
                                    np.zeros(nu.shape + (3,)), data)

    def _linear_data_except(self, changed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(K_lin data of the linear cells not in ``changed``, the linear cells in it), cached
        per set of changed cells (a translation of one body always changes the same ones)."""
        cache = self.__dict__.setdefault("_linear_except_cache", {})
        key = changed.tobytes()
        if key not in cache:
            lin = self.law.linear_cells
            inside = np.isin(lin, changed)
            cache[key] = (self._scatter_linear(lin[~inside],
                                               np.zeros(self.pattern.indices.size)), lin[inside])
        return cache[key]

    def linear_tangent_data(self) -> np.ndarray:
        """CSR data (over the pattern) of K_lin = Σ_linear cells ∫ ν curl N_a · curl N_b dV; a
        moved problem adds its changed cells to its reference's others (round-off)."""
        data = self.__dict__.get("_linear_data")
        if data is None:
            ref = self.reference_problem
            if ref is not None and ref is not self and self.changed_cells is not None:
                base, cells = ref._linear_data_except(self.changed_cells)
                data = self._scatter_linear(cells, base.copy())
            else:
                data = self._scatter_linear(self.law.linear_cells,
                                            np.zeros(self.pattern.indices.size))
            self._linear_data = data
        return data

    def tangent_matrix(self, state: tuple, compiled: bool = True) -> sp.csr_matrix:
        """The exact tangent -∂R/∂a at the fields ``state`` = (B, ν, extra, w) of every cell
        (compiled: K_lin plus the saturating cells; else every cell by numpy)."""
        B, nu, extra, _ = state
        if compiled:
            data = self.linear_tangent_data().copy()
            scatter_tangent_data(self.basis, self.pattern, self.law.nonlinear_cells, nu, extra,
                                 B, data)
            return self._reduce_matrix(self.pattern.csr(data))
        return self._reduce_matrix(self.pattern.matrix(assemble_tangent(self.basis, nu, extra,
                                                                        B)))

    # --- solve -----------------------------------------------------------------------------
    def _full(self, a_free: np.ndarray) -> np.ndarray:
        """Values of every edge of the mesh (zero on fixed edges) from the unknowns."""
        a_free = self.cell_dofs(a_free)
        x = np.zeros(self.mesh.n_edges)
        free = self.pattern.free_index >= 0
        x[free] = a_free[self.pattern.free_index[free]]
        return x

    def rhs(self, currents_A: dict[str, float]) -> np.ndarray:
        f = np.zeros(self.dofs)
        for coil in self.geometry.coils:
            f += float(currents_A.get(coil.name, coil.current_A)) * self.source_unit[coil.name]
        return f

    def residual_function(self, f: np.ndarray, compiled: bool = True
                          ) -> Callable[[np.ndarray], tuple[np.ndarray, float, tuple]]:
        """R(a) = f - ∫ H(curl A) · curl N dV at free-DOF values a, returned with the energy
        Π(a) [J] and the fields (B, ν, extra, w) of every cell: compiled (K_lin a plus the
        saturating cells' vectors) or by the numpy forms over every cell (the reference)."""
        if not compiled:
            def residual_reference(a):
                B = self.basis.curl(self._full(a))
                nu, extra, w = self.law.evaluate(B)
                H = nu[:, :, None] * B
                R = f - self._reduce(self.pattern.vector(assemble_vector(self.basis, H),
                                                         self.basis.dofs))
                energy = float(np.sum(w * self.basis.dx) - f @ a)
                return R, energy, (B, nu, extra, w)
            return residual_reference

        K_lin = self.pattern.csr(self.linear_tangent_data())
        cells, free_index = np.arange(self.mesh.n_cells), self.pattern.free_index
        if self.constraint is not None:
            def residual_constrained(a):
                a_cells = self.cell_dofs(a)
                R = -(K_lin @ a_cells)
                B, nu, extra, w, energy = self.law.fields(self.basis, cells, a_cells,
                                                          free_index, R, VECTOR_NONLINEAR)
                return f + self._reduce(R), energy - float(f @ a), (B, nu, extra, w)
            return residual_constrained

        def residual_compiled(a):
            R = f - K_lin @ a
            B, nu, extra, w, energy = self.law.fields(self.basis, cells, a, free_index, R,
                                                      VECTOR_NONLINEAR)
            return R, energy - float(f @ a), (B, nu, extra, w)
        return residual_compiled

    def solve(self, currents_A: dict[str, float] | None = None, *, a0: np.ndarray | None = None,
              rtol: float = DEFAULT_RTOL, max_iterations: int = 30, strict: bool = True,
              reuse: Factor | None = None, precondition_tangent: bool = True,
              compiled: bool = True, tangent_rtol: float = TANGENT_CG_RTOL) -> "Solution":
        """Solve for the coil currents [A] (default: each coil's ``current_A``).

        ``precondition_tangent``: later K_t solves (inductance, ∂A/∂i) run conjugate
        gradients preconditioned with Newton's last factor instead of factorising K_t, to
        relative residual ``tangent_rtol``.

        ``a0``: warm start (free DOFs of a previous solution on the same topology).
        ``compiled``: the split residual of compiled loops (see the module docstring);
        False: the numpy forms over every cell (the reference).
        """
        currents = {c.name: float((currents_A or {}).get(c.name, c.current_A))
                    for c in self.geometry.coils}
        f = self.rhs(currents)

        residual = self.residual_function(f, compiled)

        start = np.zeros(self.dofs) if a0 is None else np.asarray(a0, float)
        result = newton(residual, lambda state: self.tangent_matrix(state, compiled),
                        float(np.linalg.norm(f)), start,
                        linear=self.law.is_linear, rtol=rtol, max_iterations=max_iterations,
                        backend=self.backend, strict=strict, reuse=reuse)
        if result.factor is None and self.law.is_linear and reuse is not None:
            result.factor = reuse
        sol = Solution(self, currents, result, result.state, compiled=compiled)
        if result.factor is None and precondition_tangent:
            sol._precond = result.last_factor
            sol.tangent_rtol = tangent_rtol
        return sol


class Solution:
    """Fields and integral quantities of one solve (whole-model values: symmetry copies are
    accounted for)."""

    def __init__(self, problem: MagnetostaticProblem, currents_A: dict[str, float],
                 newton_result: NewtonResult, state: Any, *, compiled: bool = True) -> None:
        self.problem = problem
        self.currents_A = currents_A
        self.newton = newton_result
        self.a = newton_result.a
        self.B, self.nu, self.extra, self.w = state
        self.compiled = compiled  # K_t assembled by the compiled loops (else numpy)
        self._factor = newton_result.factor
        # a factor of a nearby tangent on this topology (preconditioner for K_t solves)
        self._precond: Factor | None = None
        self.tangent_rtol = TANGENT_CG_RTOL  # relative residual of the CG tangent solves
        self._unit: dict[str, np.ndarray] = {}  # K_t⁻¹ f_k by coil
        # starts for the CG tangent solves (K_t⁻¹ f_k of a nearby solution, same DOFs)
        self.unit_guess: dict[str, np.ndarray] = {}
        self.stats: dict[str, int] = {}

    @property
    def converged(self) -> bool:
        return self.newton.converged

    @property
    def H(self) -> np.ndarray:
        return self.nu[:, :, None] * self.B

    def edge_values(self) -> np.ndarray:
        return self.problem._full(self.a)

    def energy_J(self) -> float:
        """W = ∫ ∫0^B H·dB dV."""
        return float(np.sum(self.w * self.problem.basis.dx)) * self.problem.copies

    def coenergy_J(self) -> float:
        """W' = ∫ (H·B - w) dV."""
        hb = self.nu * np.einsum("eqi,eqi->eq", self.B, self.B)
        return float(np.sum((hb - self.w) * self.problem.basis.dx)) * self.problem.copies

    def flux_linkage_Wb(self, coil: str) -> float:
        """ψ = ∫ B · τ dV (= ∫ A · J/i dV) = fᵀ a with f the coil's unit source vector (the
        same quadrature; on a moved mesh, the source the solve used)."""
        return float(self.problem.source_unit[coil] @ self.a) * self.problem.copies

    def tangent_matrix(self) -> sp.csr_matrix:
        """The exact tangent K_t at this solution (CSR over the free DOFs)."""
        return self.problem.tangent_matrix((self.B, self.nu, self.extra, self.w), self.compiled)

    def _tangent_solve(self, F: np.ndarray, guesses: list | None = None) -> np.ndarray:
        """K_t⁻¹ F at this solution. Without a factor of K_t but with one of a nearby tangent
        on the same topology (the chord factor Newton started from), preconditioned conjugate
        gradients on the exact K_t to relative residual ``tangent_rtol`` replace a fresh
        factorisation (fallback: factorise when CG stalls)."""
        F = np.asarray(F, float)
        if self._factor is None and self._precond is not None:
            K = self.tangent_matrix()
            cols = F.reshape(F.shape[0], -1)
            out = np.empty_like(cols)
            for j in range(cols.shape[1]):
                x = pcg(K, cols[:, j], self._precond, rtol=self.tangent_rtol,
                        max_iterations=TANGENT_CG_MAX_ITERATIONS,
                        x0=guesses[j] if guesses is not None else None)
                if x is None:
                    self._factor = factorize(K, self.problem.backend)
                    return self._factor.solve(F)
                out[:, j] = x
            self.stats["tangent_cg"] = self.stats.get("tangent_cg", 0) + 1
            return out.reshape(F.shape)
        return self.tangent_factor().solve(F)

    def tangent_factor(self) -> Factor:
        """Factor of the exact tangent at this solution (reused when the problem is linear)."""
        if self._factor is None:
            self._factor = factorize(self.tangent_matrix(), self.problem.backend)
        return self._factor

    def incremental_inductance_H(self) -> dict[str, dict[str, float]]:
        """L_jk = ∂ψ_j/∂i_k at constant pose = f_jᵀ K_t⁻¹ f_k."""
        names = [c.name for c in self.problem.geometry.coils]
        F = np.stack([self.problem.source_unit[n] for n in names], axis=1)
        X = self._unit_solutions(names)
        L = F.T @ X.reshape(F.shape) * self.problem.copies
        return {a: {b: float(L[i, j]) for j, b in enumerate(names)} for i, a in enumerate(names)}

    def _unit_solutions(self, names: list[str]) -> np.ndarray:
        """K_t⁻¹ f_k for the coils ``names`` (columns), computed once per solution."""
        missing = [n for n in names if n not in self._unit]
        if missing:
            F = np.stack([self.problem.source_unit[n] for n in missing], axis=1)
            guesses = [self.unit_guess.get(n) for n in missing]
            X = self._tangent_solve(F, guesses if any(g is not None for g in guesses)
                                    else None).reshape(F.shape)
            for j, n in enumerate(missing):
                self._unit[n] = X[:, j]
        return np.stack([self._unit[n] for n in names], axis=1)

    def dflux_dcurrent_solution(self, coil: str) -> np.ndarray:
        return self._unit_solutions([coil])[:, 0]
