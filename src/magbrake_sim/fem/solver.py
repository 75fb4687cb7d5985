"""Sparse direct factorisations and Newton's method with exact Jacobian and line search.

The gauged tangent is symmetric positive definite. Backends (chosen by measurement, see
benchmarks/results_fem.md): ``superlu`` (scipy's SuperLU in symmetric mode, no pivoting, on
the matrix pre-permuted by the mesh's geometric nested dissection: 6-30x faster than SuperLU's
own orderings here, on par with PARDISO), ``superlu_mmd`` / ``superlu_colamd`` (SuperLU's own
orderings, for comparison) and ``pardiso`` (MKL PARDISO through pypardiso, SPD, if installed).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, TypeVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ModelError, SolverError

__all__ = ["factorize", "Factor", "NewtonResult", "newton", "pcg", "BACKENDS"]

BACKENDS = ("superlu", "superlu_mmd", "superlu_colamd", "pardiso")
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
# (1e-6: L_inc = fᵀx and ∂(F, M)/∂i err by ~rtol² in the energy norm; measured within 2e-9
# of the factorised tangent, and 2e-7 on the real window against 1e-8 with stale
# preconditioners, test/fem/test_reuse.py)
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


def factorize(matrix: sp.csr_matrix, backend: str = "superlu") -> Factor:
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


def newton(residual: Callable[[np.ndarray], tuple[np.ndarray, float, _State]],
           tangent: Callable[[_State], sp.csr_matrix],
           rhs_norm: float, a0: np.ndarray, *, linear: bool, rtol: float = DEFAULT_RTOL,
           max_iterations: int = 30, backend: str = "superlu", strict: bool = True,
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
        if chord is not None:
            d = chord.solve(R)
        else:
            factor = factorize(tangent(state), backend)
            d = factor.solve(R)
            steps += 1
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
