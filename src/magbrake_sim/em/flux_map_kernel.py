"""Compiled (numba) evaluation of the ``flux_map`` model, in the compiled EM kernels' common
signature, so that ``method="compiled"`` runs the default configuration's model.

The model (:class:`magbrake_sim.fem.models.FluxMapModel`) is a bicubic tensor-product spline
of the co-energy W'(i, s), s = log(y + y_s) (scipy's RectBivariateSpline, FITPACK
coefficients); ψ = ∂W'/∂i, ∂ψ/∂i, F_y = ∂W'/∂y and ∂ψ/∂y are its derivatives, so force and
flux linkage stay energy-consistent. Below the map (contact penetration) W' continues
linearly in y with the edge force. This kernel evaluates the same spline with de Boor's
basis-function derivatives (The NURBS Book, algorithm A2.3) and applies the same clipping and
continuation: it equals ``FluxMapModel.evaluate`` to rounding (test/fem/test_registry.py).
No physics is defined here that the Python model does not define.
"""
from __future__ import annotations

import numba
import numpy as np

_DEGREE = 3


@numba.njit(cache=True)
def _span(knots, x):
    """Index l of the knot interval [t_l, t_l+1) holding x, clamped to the spline's range."""
    k = _DEGREE
    count = knots.shape[0] - k - 1  # basis functions
    if x >= knots[count]:
        return count - 1
    if x <= knots[k]:
        return k
    lo, hi = k, count
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if x >= knots[mid]:
            lo = mid
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _basis_derivatives(knots, span, x, orders, ders, ndu, left, right, a):
    """ders[d, r] = d-th derivative of the basis function span − 3 + r at x, d <= orders."""
    k = _DEGREE
    ndu[0, 0] = 1.0
    for j in range(1, k + 1):
        left[j] = x - knots[span + 1 - j]
        right[j] = knots[span + j] - x
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    for j in range(k + 1):
        ders[0, j] = ndu[j, k]
    for r in range(k + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for d in range(1, orders + 1):
            value = 0.0
            rk, pk = r - d, k - d
            if r >= d:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                value = a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = d - 1 if r - 1 <= pk else k - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                value += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, d] = -a[s1, d - 1] / ndu[pk + 1, r]
                value += a[s2, d] * ndu[r, pk]
            ders[d, r] = value
            s1, s2 = s2, s1
    factor = float(k)
    for d in range(1, orders + 1):
        for j in range(k + 1):
            ders[d, j] *= factor
        factor *= k - d


@numba.njit(cache=True)
def flux_map_packed(current, pose, params, tables, guess, out):
    """The flux_map model over n pads (see the module docstring). params (n, 1): unused
    (identical pads); tables: [nx, ny, i_max, y_min, y_max, y_s, knots_i (nx), knots_s (ny),
    coefficients ((nx − 4)(ny − 4))]."""
    nx, ny = int(tables[0]), int(tables[1])
    i_max, y_min, y_max, shift = tables[2], tables[3], tables[4], tables[5]
    tx = tables[6:6 + nx]
    ty = tables[6 + nx:6 + nx + ny]
    coef = tables[6 + nx + ny:]
    cols = ny - _DEGREE - 1
    dx, dy = np.empty((3, 4)), np.empty((2, 4))
    ndu, left, right, a = np.empty((4, 4)), np.empty(4), np.empty(4), np.empty((2, 4))
    for p in range(current.shape[0]):
        i = current[p]
        ic = min(max(i, -i_max), i_max)
        gap = pose[p, 1]
        y = min(max(gap, y_min), y_max)
        s = np.log(y + shift)
        ds_dy = 1.0 / (y + shift)
        lx, ly = _span(tx, ic), _span(ty, s)
        _basis_derivatives(tx, lx, ic, 2, dx, ndu, left, right, a)
        _basis_derivatives(ty, ly, s, 1, dy, ndu, left, right, a)
        # S^(a, b) = Σ c[q, r] N_q^(a)(i) M_r^(b)(s) for (a, b) in (0..2) × (0..1)
        w = np.zeros((3, 2))
        for q in range(4):
            row = (lx - _DEGREE + q) * cols + (ly - _DEGREE)
            for r in range(4):
                c = coef[row + r]
                for da in range(3):
                    for db in range(2):
                        w[da, db] += c * dx[da, q] * dy[db, r]
        fy = w[0, 1] * ds_dy
        dpsi_dy = w[1, 1] * ds_dy
        below = min(gap - y_min, 0.0)
        coenergy = w[0, 0] + fy * below
        psi = w[1, 0] + dpsi_dy * below
        inductance = w[2, 0] + w[2, 1] * ds_dy * below
        for c in range(out.shape[1]):
            out[p, c] = 0.0
        out[p, 0] = psi
        out[p, 1] = inductance
        out[p, 3] = dpsi_dy
        out[p, 9] = fy
        out[p, 14] = i * psi - coenergy
        out[p, 15] = coenergy
