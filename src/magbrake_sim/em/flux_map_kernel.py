"""Compiled (numba) evaluation of the ``flux_map`` model, in the compiled EM kernels' common
signature, so that ``method="compiled"`` runs the default configuration's model.

The model (:class:`magbrake_sim.fem.models.FluxMapModel`) is a bicubic tensor-product spline
of the co-energy W'(i, s), s = log(y + y_s) (scipy's RectBivariateSpline, FITPACK
coefficients); ψ = ∂W'/∂i, ∂ψ/∂i, F_y = ∂W'/∂y and ∂ψ/∂y are its derivatives, so force and
flux linkage stay energy-consistent. Below the map (contact penetration) W' continues
linearly in y with the edge force. The spline is converted once (:func:`power_basis_tables`)
from B-spline coefficients to one bicubic polynomial per knot patch in local coordinates
(basis-function derivatives at each span's left end by de Boor's algorithm, The NURBS Book
A2.3), so an evaluation is two interval searches and a few dozen multiply-adds, without the
divisions of de Boor's recursion (about 4× cheaper). The kernel applies the same clipping and
continuation as ``FluxMapModel.evaluate_reference`` and equals it to rounding
(test/core/test_compiled.py). No physics is defined here that the Python model does not define.
"""
from __future__ import annotations

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)

_DEGREE = 3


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


_HEADER = 6  # n_i_spans, n_s_spans, i_max, y_min, y_max, y_s


@numba.njit(cache=True)
def _span_polynomials(knots, span, poly, ders, ndu, left, right, a):
    """poly[q, d]: coefficient of u^d, u = x − knots[span], of the basis function span − 3 + q
    on [knots[span], knots[span + 1]) (its Taylor coefficients at the span's left end)."""
    _basis_derivatives(knots, span, knots[span], _DEGREE, ders, ndu, left, right, a)
    factorial = 1.0
    for d in range(_DEGREE + 1):
        if d > 0:
            factorial *= d
        for q in range(_DEGREE + 1):
            poly[q, d] = ders[d, q] / factorial


@numba.njit(cache=True)
def _patch_coefficients(knots_i, knots_s, coefficients, out):
    """out[j, m, a, b]: coefficient of u^a v^b of the spline on patch (j, m), u = i − t_i[j+3],
    v = s − t_s[m+3] (the patch's lower corner); empty spans (repeated knots) get zeros, and
    the evaluation never selects them."""
    k = _DEGREE
    cols = knots_s.shape[0] - k - 1
    ders = np.empty((k + 1, k + 1))
    ndu, left, right, a = np.empty((4, 4)), np.empty(4), np.empty(4), np.empty((2, 4))
    poly_i, poly_s = np.empty((k + 1, k + 1)), np.empty((k + 1, k + 1))
    out[:] = 0.0
    for j in range(out.shape[0]):
        li = j + k
        if knots_i[li + 1] <= knots_i[li]:
            continue
        _span_polynomials(knots_i, li, poly_i, ders, ndu, left, right, a)
        for m in range(out.shape[1]):
            ls = m + k
            if knots_s[ls + 1] <= knots_s[ls]:
                continue
            _span_polynomials(knots_s, ls, poly_s, ders, ndu, left, right, a)
            for da in range(k + 1):
                for db in range(k + 1):
                    total = 0.0
                    for q in range(k + 1):
                        row = (li - k + q) * cols + (ls - k)
                        for r in range(k + 1):
                            total += coefficients[row + r] * poly_i[q, da] * poly_s[r, db]
                    out[j, m, da, db] = total


def power_basis_tables(knots_i: np.ndarray, knots_s: np.ndarray, coefficients: np.ndarray,
                       i_max_A: float, y_range_m: tuple[float, float],
                       log_shift_m: float) -> np.ndarray:
    """The tables :func:`flux_map_packed` takes, from a bicubic FITPACK spline of W'(i, s):
    [n_i_spans, n_s_spans, i_max, y_min, y_max, y_s, breaks_i, breaks_s, patches (16 each)]."""
    k = _DEGREE
    knots_i, knots_s = np.asarray(knots_i, float), np.asarray(knots_s, float)
    breaks_i, breaks_s = knots_i[k:knots_i.size - k], knots_s[k:knots_s.size - k]
    patches = np.empty((breaks_i.size - 1, breaks_s.size - 1, k + 1, k + 1))
    _patch_coefficients(knots_i, knots_s, np.asarray(coefficients, float), patches)
    return np.concatenate([[breaks_i.size - 1, breaks_s.size - 1, i_max_A, *y_range_m,
                            log_shift_m], breaks_i, breaks_s, patches.ravel()])


@numba.njit(cache=True, inline="always")
def _interval(breaks, x):
    """Index j of [breaks[j], breaks[j+1]) holding x, clamped to the first and last interval."""
    last = breaks.shape[0] - 2
    if x >= breaks[last]:
        return last
    lo, hi = 0, last
    while hi > lo:
        mid = (lo + hi + 1) // 2
        if x >= breaks[mid]:
            lo = mid
        else:
            hi = mid - 1
    return lo


@numba.njit(cache=True, inline="always")
def flux_map_packed(current, pose, params, tables, guess, out):
    """The flux_map model over n pads (see the module docstring). params (n, 1): unused
    (identical pads); tables: :func:`power_basis_tables`."""
    n_i, n_s = int(tables[0]), int(tables[1])
    i_max, y_min, y_max, shift = tables[2], tables[3], tables[4], tables[5]
    breaks_i = tables[_HEADER:_HEADER + n_i + 1]
    breaks_s = tables[_HEADER + n_i + 1:_HEADER + n_i + n_s + 2]
    patches = tables[_HEADER + n_i + n_s + 2:]
    for p in range(current.shape[0]):
        i = current[p]
        ic = min(max(i, -i_max), i_max)
        gap = pose[p, 1]
        y = min(max(gap, y_min), y_max)
        s = np.log(y + shift)
        ds_dy = 1.0 / (y + shift)
        j, m = _interval(breaks_i, ic), _interval(breaks_s, s)
        u, v = ic - breaks_i[j], s - breaks_s[m]
        base = (j * n_s + m) * 16
        # g_a(v) = Σ_b P[a, b] v^b and its v-derivative, then Horner in u for Σ_a g_a u^a
        # and its first two u-derivatives (p2, q2: half the second).
        p0 = p1 = p2 = q0 = q1 = q2 = 0.0
        for a in range(3, -1, -1):
            row = base + 4 * a
            g = ((patches[row + 3] * v + patches[row + 2]) * v + patches[row + 1]) * v \
                + patches[row]
            gv = (3.0 * patches[row + 3] * v + 2.0 * patches[row + 2]) * v + patches[row + 1]
            p2 = p2 * u + p1
            p1 = p1 * u + p0
            p0 = p0 * u + g
            q2 = q2 * u + q1
            q1 = q1 * u + q0
            q0 = q0 * u + gv
        # W', ∂W'/∂i = ψ, ∂²W'/∂i², and their s-derivatives.
        fy = q0 * ds_dy
        dpsi_dy = q1 * ds_dy
        below = min(gap - y_min, 0.0)
        coenergy = p0 + fy * below
        psi = p1 + dpsi_dy * below
        inductance = 2.0 * p2 + 2.0 * q2 * ds_dy * below
        for c in range(out.shape[1]):
            out[p, c] = 0.0
        out[p, 0] = psi
        out[p, 1] = inductance
        out[p, 3] = dpsi_dy
        out[p, 9] = fy
        out[p, 14] = i * psi - coenergy
        out[p, 15] = coenergy
