"""W = I − h d J solved per pad (block LU) plus the rank-1 circuit coupling (Sherman–Morrison).

The Jacobian's position rows are exactly ṙ = v, θ̇ = ω, so each pad's positions are eliminated
and a REDUCED × REDUCED system remains for (j, T, v, ω): ``lu[k, :REDUCED, :REDUCED]`` holds
its LU, ``lu[k, :REDUCED, REDUCED:]`` h d ∂f/∂(r, θ) of its rows and ``lu[k, REDUCED, 0]``
h d (see factor).
"""
from __future__ import annotations

import math

import numba

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .layout import LS_POSITION, LS_VELOCITY, NL, REDUCED

__all__ = ["D", "factor", "solve"]

D = 1.0 / (2.0 + math.sqrt(2.0))  # the Rosenbrock-W method's d (W = I − h d J)
_HD = REDUCED  # row of lu[k] that holds h d
_VELOCITY = 2  # the reduced system's first velocity unknown (after j, T)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def lu_factor(lu, piv, k):
    """In-place LU with partial pivoting of pad k's reduced system lu[k, :8, :8] (indexed
    through k rather than on a view: cheaper at this size)."""
    for c in range(REDUCED):
        p = c
        big = abs(lu[k, c, c])
        for r in range(c + 1, REDUCED):
            if abs(lu[k, r, c]) > big:
                big = abs(lu[k, r, c])
                p = r
        piv[k, c] = p
        if p != c:
            for q in range(REDUCED):
                lu[k, c, q], lu[k, p, q] = lu[k, p, q], lu[k, c, q]
        inv = 1.0 / lu[k, c, c]
        for r in range(c + 1, REDUCED):
            lu[k, r, c] *= inv
            f = lu[k, r, c]
            if f != 0.0:
                for q in range(c + 1, REDUCED):
                    lu[k, r, q] -= f * lu[k, c, q]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def lu_solve(lu, piv, k, x):
    for c in range(REDUCED):
        p = piv[k, c]
        if p != c:
            x[c], x[p] = x[p], x[c]
    for r in range(1, REDUCED):
        s = x[r]
        for q in range(r):
            s -= lu[k, r, q] * x[q]
        x[r] = s
    for r in range(REDUCED - 1, -1, -1):
        s = x[r]
        for q in range(r + 1, REDUCED):
            s -= lu[k, r, q] * x[q]
        x[r] = s / lu[k, r, r]


@numba.njit(cache=True, inline="always", error_model="numpy")
def reduced_local(a):
    """Local state of the reduced system's unknown a: j, T, then v (3), ω (3)."""
    return a if a < _VELOCITY else a + (LS_VELOCITY - _VELOCITY)


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def block_solve(lu, piv, index, b, local):
    """b <- D⁻¹ b for the block-diagonal W: x_p = b_p + h d x_v(p) for the positions, the
    reduced system for the rest. ``index``: layout.index_map; ``local``: NL + REDUCED
    scratch."""
    n = lu.shape[0]
    x = local[NL:]
    for k in range(n):
        for ls in range(NL):
            local[ls] = b[index[k, ls]]
        for a in range(REDUCED):
            v = local[reduced_local(a)]
            for q in range(6):
                v += lu[k, a, REDUCED + q] * local[LS_POSITION + q]
            x[a] = v
        lu_solve(lu, piv, k, x)
        hd = lu[k, _HD, 0]
        for q in range(6):
            b[index[k, LS_POSITION + q]] = local[LS_POSITION + q] + hd * x[_VELOCITY + q]
        for a in range(REDUCED):
            b[index[k, reduced_local(a)]] = x[a]


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def factor(jac, coupling, h, lu, piv, index, z, local, multiplicity):
    """LU of each pad's I − h d J_k, and z = D⁻¹u for the rank-1 term u wᵀ (u_k = h d R/L_k
    in pad k's current row; w = ``multiplicity``, since I_s = Σ w_k j_k). Returns 1 + wᵀz
    (Sherman–Morrison denominator)."""
    n = jac.shape[0]
    hd = h * D
    for k in range(n):
        for a in range(REDUCED):
            ra = reduced_local(a)
            for b in range(REDUCED):
                w = -hd * jac[k, ra, reduced_local(b)]
                if b >= _VELOCITY:  # the position paired with velocity b, eliminated
                    w -= hd * hd * jac[k, ra, b]
                lu[k, a, b] = w
            lu[k, a, a] += 1.0
            for q in range(6):
                lu[k, a, REDUCED + q] = hd * jac[k, ra, LS_POSITION + q]
        lu[k, _HD, 0] = hd
        lu_factor(lu, piv, k)
    z[:] = 0.0
    for k in range(n):
        z[k] = hd * coupling[k]
    block_solve(lu, piv, index, z, local)
    total = 1.0
    for k in range(n):
        total += multiplicity[k] * z[k]
    return total


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def solve(lu, piv, index, z, denominator, b, local, multiplicity):
    """b <- W⁻¹ b (Sherman–Morrison on the block-diagonal LU)."""
    n = lu.shape[0]
    block_solve(lu, piv, index, b, local)
    s = 0.0
    for k in range(n):
        s += multiplicity[k] * b[k]
    f = s / denominator
    for i in range(b.shape[0]):
        b[i] -= f * z[i]
