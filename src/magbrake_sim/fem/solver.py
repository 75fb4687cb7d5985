"""Linear solvers (sparse direct factorisations, preconditioned CG) and Newton's method with exact
Jacobian and line search.

The gauged tangent is symmetric positive definite. Backends (chosen by measurement, see
benchmarks/results_fem.md): ``superlu`` (scipy's SuperLU in symmetric mode, no pivoting, on
the matrix pre-permuted by the mesh's geometric nested dissection: 6-30x faster than SuperLU's
own orderings here, on par with PARDISO), ``superlu_mmd`` / ``superlu_colamd`` (SuperLU's own
orderings, for comparison) and ``pardiso`` (MKL PARDISO through pypardiso, SPD, if installed).

``iterative``: conjugate gradients on the ungauged curl-curl system (every edge off the
Dirichlet boundary is an unknown; the system is singular on discrete gradients, and CG
converges on it because the right-hand sides are orthogonal to them) preconditioned by the
Hiptmair-Xu auxiliary-space method (:class:`AuxiliarySpace`). Its memory grows linearly with
the DOFs, the direct factor's like n^(4/3). ``auto``: direct below ``AUTO_ITERATIVE_MIN_DOFS``
unknowns, iterative above.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, TypeVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ModelError, SolverError
from .gauge import free_dofs
from .ordering import nested_dissection

__all__ = ["factorize", "Factor", "NewtonResult", "newton", "pcg", "BACKENDS", "AuxiliarySpace",
           "IterativeFactor", "linear_backend", "unknowns"]

DIRECT_BACKENDS = ("superlu", "superlu_mmd", "superlu_colamd", "pardiso")
BACKENDS = DIRECT_BACKENDS + ("iterative", "auto")
# Table 1: relative tolerance of the nonlinear solver
DEFAULT_RTOL = 2.5e-6
_ARMIJO_C = 1e-4  # sufficient-decrease constant of the energy line search
_MAX_HALVINGS = 12
_State = TypeVar("_State")  # what the residual returns besides R and Π, for the tangent
# Relative size of the energy's round-off (its sum over cells, a few thousand ulps): a step
# whose energy change is below it cannot be judged by the energy, and is accepted when it
# lowers the residual norm (near tight tolerances, 1e-11, the Armijo test on round-off noise
# otherwise halves steps at random and stalls)
ENERGY_ROUND_OFF = 1e-12
# K_t solves (∂A/∂i for the inductance and reciprocity) by conjugate gradients preconditioned
# with a nearby tangent's factor: relative residual reached, else factorise
# (1e-6: L_inc = fᵀx and ∂(F, M)/∂i err by ~rtol² in the energy norm; test/fem/test_reuse.py
# bounds them against the factorised tangent)
TANGENT_CG_RTOL = 1e-6
TANGENT_CG_MAX_ITERATIONS = 25


class Factor:
    """A factorised SPD matrix: ``solve(b)`` for one or several right-hand sides."""

    def __init__(self, matrix: sp.csr_matrix, backend: str = "superlu") -> None:
        self.backend = backend
        self.n = matrix.shape[0]
        t0 = time.perf_counter()
        if backend in ("superlu", "superlu_mmd", "superlu_colamd"):
            # "superlu": the DOFs are already numbered in nested-dissection order
            spec = {"superlu": "NATURAL", "superlu_mmd": "MMD_AT_PLUS_A",
                    "superlu_colamd": "COLAMD"}[backend]
            symmetric = backend != "superlu_colamd"
            self._lu = spla.splu(matrix.tocsc(), permc_spec=spec,
                                 diag_pivot_thresh=0.0 if symmetric else 1.0,
                                 options=dict(SymmetricMode=True) if symmetric else {})
            self.fill = int(self._lu.L.nnz + self._lu.U.nnz)
        elif backend == "pardiso":
            try:
                import pypardiso
            except ImportError:
                raise ModelError("fem solver backend 'pardiso' needs the pypardiso package "
                                 "(pip install pypardiso)") from None
            self._pardiso = pypardiso.PyPardisoSolver(mtype=2)
            self._pardiso.set_statistical_info_off()
            self._upper = sp.triu(matrix, format="csr")
            self._pardiso.factorize(self._upper)
            self.fill = -1
        else:
            raise ModelError(f"fem solver backend {backend!r} unknown; choose from {BACKENDS}")
        self.factor_time_s = time.perf_counter() - t0

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self.backend == "pardiso":
            return self._pardiso.solve(self._upper, np.ascontiguousarray(b))
        return self._lu.solve(np.asarray(b, dtype=float))

    def release(self) -> None:
        if self.backend == "pardiso":
            self._pardiso.free_memory(everything=True)


def pcg(K: sp.csr_matrix, b: np.ndarray, precond: "Factor", *, rtol: float,
        max_iterations: int, x0: np.ndarray | None = None) -> np.ndarray | None:
    """Conjugate gradients on the SPD ``K`` preconditioned by the factor of a nearby SPD
    matrix; the solution at relative residual ``rtol``, or None if not reached. ``x0``: the
    start (e.g. the previous time step's solution; default the preconditioner's solve of
    ``b``); the stopping test is the same either way."""
    nb = float(np.linalg.norm(b))
    if nb == 0.0:
        return np.zeros_like(b)
    x = precond.solve(b) if x0 is None else np.array(x0, dtype=float)
    r = b - K @ x
    if np.linalg.norm(r) <= rtol * nb:
        return x
    z = precond.solve(r)
    p = z.copy()
    rz = float(r @ z)
    for _ in range(max_iterations):
        if np.linalg.norm(r) <= rtol * nb:
            return x
        Kp = K @ p
        alpha = rz / float(p @ Kp)
        x += alpha * p
        r -= alpha * Kp
        z = precond.solve(r)
        rz_new = float(r @ z)
        p = z + (rz_new / rz) * p
        rz = rz_new
    return x if np.linalg.norm(r) <= rtol * nb else None


# Iterative solves (K x = b): relative residual reached. Tight enough that Newton takes the
# steps of an exact solve and the tangent solves (inductance, ∂A/∂i) are as accurate as the
# direct path's conjugate gradients (TANGENT_CG_RTOL).
ITERATIVE_RTOL = 1e-9
ITERATIVE_MAX_ITERATIONS = 1000
# ``auto``: the iterative solver from this many gauged unknowns on (between the sizes where
# each backend was the faster: benchmarks/results_fem.md section 9)
AUTO_ITERATIVE_MIN_DOFS = 60_000
# Newton steps by the iterative solver: relative residual of the linear solve
NEWTON_FORCING = 1e-3
_AMG_MAX_COARSE = 500  # unknowns of the auxiliary AMG's coarsest level (solved directly)
_PROJECTION_RTOL = 1e-12  # relative residual of the nodal solve of AuxiliarySpace.consistent


def _boundary_nodes(mesh: Any) -> np.ndarray:
    """Nodes on an edge of the Dirichlet boundary (bool, (n_nodes,))."""
    on = np.zeros(len(mesh.nodes), dtype=bool)
    on[mesh.edge_nodes()[mesh.dirichlet_edges].ravel()] = True
    return on


def gauged_dofs(mesh: Any) -> int:
    """Unknowns of the tree-cotree gauged system: the free edges less one tree edge per node
    off the Dirichlet boundary."""
    return int(np.count_nonzero(~mesh.dirichlet_edges)
               - np.count_nonzero(~_boundary_nodes(mesh)))


class AuxiliarySpace:
    """The iterative backend of one mesh topology: the unknowns (every edge off the Dirichlet
    boundary, no gauge) and the Hiptmair-Xu auxiliary space of nodal vector fields (three
    components at every node off the boundary), mapped to edges by Π: the edge's tangent
    vector times the mean of its two nodes' vectors (exact for constant fields).

    Built on the reference mesh; moved copies of a problem share it (a preconditioner needs
    only to be close)."""

    name = "iterative"

    def __init__(self, mesh: Any, rtol: float = ITERATIVE_RTOL,
                 max_iterations: int = ITERATIVE_MAX_ITERATIONS) -> None:
        self.rtol = rtol
        self.max_iterations = max_iterations
        self.free = ~np.asarray(mesh.dirichlet_edges, dtype=bool)
        edge_nodes = mesh.edge_nodes()
        interior = ~_boundary_nodes(mesh)
        node_index = np.full(len(mesh.nodes), -1, dtype=np.int64)
        node_index[interior] = np.arange(int(interior.sum()))
        en = edge_nodes[self.free]
        tangent = mesh.nodes[en[:, 1]] - mesh.nodes[en[:, 0]]  # (n_free, 3) [m]
        rows = np.repeat(np.arange(len(en)), 2)
        cols = node_index[en].ravel()
        ok = cols >= 0
        shape = (len(en), int(interior.sum()))
        self.pi = [sp.csr_matrix((0.5 * np.repeat(tangent[:, d], 2)[ok], (rows[ok], cols[ok])),
                                 shape=shape) for d in range(3)]
        # discrete gradient (edges x interior nodes): the null space of the ungauged system
        self.gradient = sp.csr_matrix((np.tile([-1.0, 1.0], len(en))[ok], (rows[ok], cols[ok])),
                                      shape=shape)
        restriction = getattr(mesh, "auxiliary_restriction", None)
        if restriction is not None:
            # a locally refined mesh: the unknowns are its true edges, the auxiliary space's
            # nodes its true nodes (hanging ones follow by the trilinear constraints)
            true_edges, nodal = restriction()
            self.pi = [sp.csr_matrix(true_edges @ (p @ nodal)) for p in self.pi]
            self.gradient = sp.csr_matrix(true_edges @ (self.gradient @ nodal))
        self._laplacian_amg: Any = None

    def consistent(self, b: np.ndarray) -> np.ndarray:
        """``b`` less its component along the discrete gradients, G (GᵀG)⁻¹ Gᵀ b.

        Right-hand sides are orthogonal to the gradients in exact arithmetic, but a Newton
        residual R = f - K a carries round-off of the size of f there, which becomes a large
        share of R as it converges; CG on the singular system cannot reduce that share and
        diverges along the null space once it dominates."""
        if self._laplacian_amg is None:
            G = self.gradient
            self._laplacian_amg = _amg_hierarchy(sp.csr_matrix(G.T @ G))
        g = self.gradient.T @ b
        if not np.any(g):
            return b
        y = self._laplacian_amg.solve(g, tol=_PROJECTION_RTOL, maxiter=100, accel="cg")
        return b - self.gradient @ y

    def factorize(self, matrix: sp.csr_matrix) -> "IterativeFactor":
        return IterativeFactor(matrix, self)


def _amg_hierarchy(matrix: sp.csr_matrix) -> Any:
    """pyamg's smoothed-aggregation hierarchy of an SPD matrix (coarsest level by LU)."""
    try:
        import pyamg  # type: ignore[import-untyped]
    except ImportError:
        raise ModelError("fem solver backend 'iterative' needs the pyamg package "
                         "(pip install pyamg)") from None
    return pyamg.smoothed_aggregation_solver(matrix, max_coarse=_AMG_MAX_COARSE,
                                             coarse_solver="splu")


def _v_cycle(amg: Any, level: int, b: np.ndarray) -> np.ndarray:
    """One V-cycle of ``amg`` from zero on level ``level`` (pyamg's cycle on its levels,
    without its solve loop's residual norms: a symmetric operator, used as a preconditioner)."""
    lv = amg.levels[level]
    x = np.zeros_like(b)
    lv.presmoother(lv.A, x, b)
    coarse_b = lv.R @ (b - lv.A @ x)
    if level == len(amg.levels) - 2:
        coarse_x = np.ravel(amg.coarse_solver(amg.levels[-1].A, coarse_b))
    else:
        coarse_x = _v_cycle(amg, level + 1, coarse_b)
    x += lv.P @ coarse_x
    lv.postsmoother(lv.A, x, b)
    return x


def _dot(a: np.ndarray, b: np.ndarray) -> float:
    """aᵀb without BLAS (a threaded BLAS dot of short vectors stalls on a loaded machine)."""
    return float(np.einsum("i,i->", a, b))


def _norm(a: np.ndarray) -> float:
    return float(np.sqrt(_dot(a, a)))


class IterativeFactor(Factor):
    """``solve(b)`` by preconditioned conjugate gradients on ``matrix`` (SPD, or semidefinite
    with b orthogonal to its null space) to relative residual ``space.rtol``.

    Preconditioner (one symmetric multiplicative Hiptmair-Xu cycle): a forward Gauss-Seidel
    sweep on the edges, the correction Σ_d Π_d M⁻¹ Π_dᵀ r in the auxiliary space, a backward
    sweep. M⁻¹ is one smoothed-aggregation AMG V-cycle (pyamg) on L = ½ Σ_d Π_dᵀ K Π_d: for an
    isotropic ν this is the ν-weighted nodal Laplacian (Σ_d |∇u × e_d|² = 2 |∇u|²), built
    from the matrix itself, so the tangent's saturated ν enters it."""

    def __init__(self, matrix: sp.csr_matrix, space: AuxiliarySpace) -> None:
        from pyamg.relaxation.relaxation import gauss_seidel  # type: ignore[import-untyped]

        t0 = time.perf_counter()
        self.backend = "iterative"
        self.space = space
        self.n = matrix.shape[0]
        K = sp.csr_matrix(matrix)
        K.sort_indices()
        self._K = K
        L = 0.5 * sum((pi.T @ (K @ pi) for pi in space.pi[1:]), space.pi[0].T @ (K @ space.pi[0]))
        L = sp.csr_matrix(0.5 * (L + L.T))  # symmetric to round-off; AMG wants it exactly
        self._amg = _amg_hierarchy(L)
        self._gauss_seidel = gauss_seidel
        self.fill = int(K.nnz + sum(level.A.nnz for level in self._amg.levels))
        self.iterations: list[int] = []  # CG iterations of each solve
        self.factor_time_s = time.perf_counter() - t0

    def _precondition(self, r: np.ndarray) -> np.ndarray:
        K = self._K
        x = np.zeros_like(r)
        self._gauss_seidel(K, x, r, iterations=1, sweep="forward")
        res = r - K @ x
        for pi in self.space.pi:
            x += pi @ _v_cycle(self._amg, 0, pi.T @ res)
        self._gauss_seidel(K, x, r, iterations=1, sweep="backward")
        return x

    def _cg(self, b: np.ndarray, rtol: float) -> np.ndarray:
        K = self._K
        x = np.zeros_like(b)
        if not np.any(b):
            self.iterations.append(0)
            return x
        b = self.space.consistent(b)
        nb = _norm(b)
        r = b.copy()
        done = 0
        # recurrences drift from the true residual in the singular (ungauged) case: restart
        # from the true residual when it is above the target while the recursive one is not
        for _ in range(3):
            z = self._precondition(r)
            p = z.copy()
            rz = _dot(r, z)
            while done < self.space.max_iterations:
                Kp = K @ p
                alpha = rz / _dot(p, Kp)
                x += alpha * p
                r -= alpha * Kp
                done += 1
                if _norm(r) <= rtol * nb:
                    break
                z = self._precondition(r)
                rz_new = _dot(r, z)
                p = z + (rz_new / rz) * p
                rz = rz_new
            r = b - K @ x
            if _norm(r) <= 2.0 * rtol * nb or done >= self.space.max_iterations:
                break
        reached = _norm(r) / nb
        if reached > 2.0 * rtol:
            raise SolverError(f"iterative solver: conjugate gradients reached relative residual "
                              f"{reached:.2e} in {done} iterations, not {rtol:.1e} "
                              f"({self.n} unknowns); use a direct backend (solver: backend: "
                              f"superlu)")
        self.iterations.append(done)
        return x

    def solve(self, b: np.ndarray, rtol: float | None = None) -> np.ndarray:
        """x with ‖b - K x‖ ≤ rtol ‖b‖ (default ``space.rtol``), for one or several columns."""
        b = np.asarray(b, dtype=float)
        tol = self.space.rtol if rtol is None else rtol
        if b.ndim == 2:
            return np.stack([self._cg(b[:, j].copy(), tol) for j in range(b.shape[1])], axis=1)
        return self._cg(b.copy(), tol)

    def release(self) -> None:
        self._amg = None


Backend = str | AuxiliarySpace


def linear_backend(backend: Backend, mesh: Any) -> Backend:
    """The backend a problem on ``mesh`` solves with: a direct backend's name, or the
    :class:`AuxiliarySpace` of the mesh for ``iterative`` (and ``auto`` from
    AUTO_ITERATIVE_MIN_DOFS unknowns); an AuxiliarySpace is returned as it is."""
    if isinstance(backend, AuxiliarySpace):
        return backend
    if backend not in BACKENDS:
        raise ModelError(f"fem solver backend {backend!r} unknown; choose from "
                         f"{', '.join(BACKENDS)}")
    if backend == "auto":
        backend = "iterative" if gauged_dofs(mesh) >= AUTO_ITERATIVE_MIN_DOFS else "superlu"
    return AuxiliarySpace(mesh) if backend == "iterative" else backend


def unknowns(mesh: Any, backend: Backend) -> tuple[np.ndarray, np.ndarray | None]:
    """(edges that are unknowns (bool), their order or None): the tree-cotree gauged edges in
    nested-dissection order for a direct backend, every edge off the Dirichlet boundary in
    mesh order for the iterative one."""
    if isinstance(backend, AuxiliarySpace):
        return backend.free, None
    free = free_dofs(mesh.edge_nodes(), mesh.dirichlet_edges, len(mesh.nodes))
    return free, nested_dissection(mesh.shape, np.nonzero(free)[0])


def factorize(matrix: sp.csr_matrix, backend: Backend = "superlu") -> Factor:
    if isinstance(backend, AuxiliarySpace):
        return backend.factorize(matrix)
    return Factor(matrix, backend)


@dataclass
class NewtonResult:
    a: np.ndarray  # free-DOF solution
    converged: bool
    iterations: int  # Newton steps taken (factorisations)
    residuals: list[float] = field(default_factory=list)  # relative residual at each iterate
    factor: Factor | None = None  # factor of the tangent at the final iterate, when exact
    time_s: float = 0.0
    last_factor: Factor | None = None  # the factor of the last step (exact or chord)
    state: Any = None  # the residual's state at ``a`` (what the tangent is evaluated from)


def _newton_step(factor: Factor, R: np.ndarray, target: float) -> np.ndarray:
    """The step K⁻¹ R; an iterative solve stops at relative residual NEWTON_FORCING (an
    inexact Newton step: the convergence stays fast while the linear residual is well below
    the nonlinear one), or at a tenth of the nonlinear ``target`` ‖R‖ if that is larger."""
    if isinstance(factor, IterativeFactor):
        norm_R = _norm(R)
        rtol = min(NEWTON_FORCING, max(factor.space.rtol, 0.1 * target / norm_R)) \
            if norm_R > 0 else NEWTON_FORCING
        return factor.solve(R, rtol)
    return factor.solve(R)


def newton(residual: Callable[[np.ndarray], tuple[np.ndarray, float, _State]],
           tangent: Callable[[_State], sp.csr_matrix],
           rhs_norm: float, a0: np.ndarray, *, linear: bool, rtol: float = DEFAULT_RTOL,
           max_iterations: int = 30, backend: "Backend" = "superlu", strict: bool = True,
           reuse: Factor | None = None) -> NewtonResult:
    """Solve R(a) = 0 where R = -∂Π/∂a for a convex energy Π.

    ``residual(a)`` returns (R, Π, state); ``tangent(state)`` the exact Jacobian -∂R/∂a.
    Backtracking on Π (Armijo) keeps saturating iterations from overshooting. ``reuse`` is a
    factor from a previous solve on the same mesh, tried first as a chord method while it
    contracts the residual at least twofold per step. Unconverged: SolverError if ``strict``,
    else the result with ``converged=False``.
    """
    t0 = time.perf_counter()
    if rhs_norm == 0.0:  # no current: the field is zero
        a0 = np.zeros_like(a0)
    a = a0.copy()
    R, energy, state = residual(a)
    if rhs_norm == 0.0:
        return NewtonResult(a, True, 0, [0.0], None, 0.0, state=state)
    scale = rhs_norm
    history = [float(np.linalg.norm(R) / scale)]
    factor = None
    steps = 0
    chord = reuse
    while history[-1] > rtol and steps < max_iterations:
        step_factor = chord
        if step_factor is None:
            step_factor = factor = factorize(tangent(state), backend)
            steps += 1
        d = _newton_step(step_factor, R, rtol * scale)
        slope = float(R @ d)
        t = 1.0
        norm_R = float(np.linalg.norm(R))
        for _ in range(_MAX_HALVINGS):
            R_new, e_new, s_new = residual(a + t * d)
            if e_new <= energy - _ARMIJO_C * t * slope or linear:
                break
            if abs(e_new - energy) <= ENERGY_ROUND_OFF * abs(energy) \
                    and float(np.linalg.norm(R_new)) < norm_R:
                break  # the energy cannot resolve this step; the residual decides
            t *= 0.5
        a = a + t * d
        R, energy, state = R_new, e_new, s_new
        history.append(float(np.linalg.norm(R) / scale))
        if chord is not None and (history[-1] > 0.5 * history[-2]
                                  or len(history) > max_iterations):
            chord = None  # not contracting (or too slowly): switch to the exact tangent
    converged = history[-1] <= rtol
    result = NewtonResult(a, converged, steps, history, factor if (linear and factor) else None,
                          time.perf_counter() - t0,
                          factor if factor is not None else reuse, state)
    if not converged and strict:
        raise SolverError(f"Newton did not converge in {steps} iterations: relative residual "
                          f"{history[-1]:.3e} > {rtol:.1e} (history "
                          f"{', '.join(f'{r:.2e}' for r in history)})")
    return result
