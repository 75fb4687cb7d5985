"""One Rosenbrock-W step (ode23s) and its dense output."""
from __future__ import annotations

import math

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from .layout import FACTORED_DENOMINATOR, FACTORED_H, FACTORED_JACOBIAN, ST_FACTOR, ST_JAC, ST_RHS
from .linalg import D, factor, solve
from .rhs import rhs

__all__ = ["dense_weights", "interpolate", "step"]

_E32 = 6.0 + math.sqrt(2.0)


@numba.njit(cache=True, inline="always", error_model="numpy")
def dense_weights(s):
    """Weights (a, b) of k1, k2 in the dense output y0 + h (a k1 + b k2) at t0 + s h."""
    a = s * (1.0 - s) / (1.0 - 2.0 * D)
    b = s * (s - 2.0 * D) / (1.0 - 2.0 * D)
    return a, b


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def interpolate(y0, k1, k2, h, s, out):
    """ode23s dense output at t0 + s h."""
    a, b = dense_weights(s)
    for i in range(y0.shape[0]):
        out[i] = y0[i] + h * (a * k1[i] + b * k2[i])


@numba.njit(cache=True, error_model="numpy", _nrt=False)
def step(t, y, h, f0, dfdt, jac, coupling, model, ws, lu, piv, index, z, local, k1, k2, k3, y1,
         f1, ynew, f2, power, stats, factored):
    """One Rosenbrock-W step: ynew, f2 = f(t + h, ynew), the error estimate in k3 and the
    power at ynew in ``power``. W is refactored only for a new step size or Jacobian:
    ``factored`` (FACTORED_*) describes the LU in lu/piv/z."""
    if factored[FACTORED_H] != h or factored[FACTORED_JACOBIAN] != stats[ST_JAC]:
        factored[FACTORED_DENOMINATOR] = factor(jac, coupling, h, lu, piv, index, z, local,
                                                model.multiplicity)
        stats[ST_FACTOR] += 1
        factored[FACTORED_H] = h
        factored[FACTORED_JACOBIAN] = stats[ST_JAC]
    denominator = factored[FACTORED_DENOMINATOR]
    multiplicity = model.multiplicity
    m = y.shape[0]
    hd = h * D
    for i in range(m):
        k1[i] = f0[i] + hd * dfdt[i]
    solve(lu, piv, index, z, denominator, k1, local, multiplicity)
    for i in range(m):
        y1[i] = y[i] + 0.5 * h * k1[i]
    rhs(t + 0.5 * h, y1, np.nan, model, ws, f1, power)
    for i in range(m):
        k2[i] = f1[i] - k1[i]
    solve(lu, piv, index, z, denominator, k2, local, multiplicity)
    for i in range(m):
        k2[i] += k1[i]
        ynew[i] = y[i] + h * k2[i]
    rhs(t + h, ynew, np.nan, model, ws, f2, power)
    for i in range(m):
        k3[i] = f2[i] - _E32 * (k2[i] - f1[i]) - 2.0 * (k1[i] - f0[i]) + hd * dfdt[i]
    solve(lu, piv, index, z, denominator, k3, local, multiplicity)
    for i in range(m):
        k3[i] = h / 6.0 * (k1[i] - 2.0 * k2[i] + k3[i])
    stats[ST_RHS] += 2
