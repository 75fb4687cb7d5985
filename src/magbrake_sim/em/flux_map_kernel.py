"""Compiled (numba) evaluation of the ``flux_map`` model, in the compiled EM kernels' common
signature, so that ``method="compiled"`` runs the default configuration's model.

The model (:class:`magbrake_sim.fem.models.FluxMapModel`) is a sum of bicubic tensor-product
splines in (i, s), s = log(y + y_s) (scipy's RectBivariateSpline, FITPACK coefficients): the
untilted co-energy W'_0(i, s) and, with a moment map, the tilt terms of pitch γ and roll α,

    W'(i, y, α, γ) = W'_0 + Σ_axis A_axis(i, s) φ2(u) + B_axis(i, s) φ4(u),  u = θ / θ_max(y),

φ2 = u², φ4 = u⁴ for |u| <= 1 continued quadratically beyond (C²), θ_max the map's tilt range
(:func:`magbrake_sim.fem.tables.tilt_range_rad`). ψ = ∂W'/∂i, ∂ψ/∂i, F_y = ∂W'/∂y, the
moments ∂W'/∂θ and ∂ψ/∂(y, θ) are its derivatives (:func:`combine`), so force, moments and
flux linkage stay energy-consistent. Below the map (contact penetration) W' continues
linearly in y with the edge force. Each spline is converted once (:func:`power_basis_tables`)
from B-spline coefficients to one bicubic polynomial per knot patch in local coordinates
(basis-function derivatives at each span's left end by de Boor's algorithm, The NURBS Book
A2.3), so an evaluation is two interval searches and a few dozen multiply-adds per spline,
without the divisions of de Boor's recursion (about 4× cheaper). The kernel applies the same
clipping and continuation as ``FluxMapModel.evaluate_reference`` (which shares
:func:`combine`) and equals it to rounding (test/core/test_compiled.py,
test/fem/test_maps_4d.py). No physics is defined here that the Python model does not define.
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


# The packed layout: [n_splines, has_tilt, radius pitch, radius roll, tilt fraction, tilt cap,
# contact gap, offset of each spline's table, the tables (power_basis_tables)]; the splines
# W'_0, then A and B of pitch, then of roll.
_PACK_HEADER = 7


def pack_tables(spline_tables: list[np.ndarray], tilt: tuple[float, float, float, float, float]
                | None = None) -> np.ndarray:
    """One array of the splines' :func:`power_basis_tables` (the untilted co-energy first) and,
    with moments, the tilt range (radius pitch, radius roll [m], fraction, cap [rad], contact
    gap [m]) and the four tilt splines."""
    n = len(spline_tables)
    if n not in (1, 5) or (n == 5) != (tilt is not None):
        raise ValueError("expected the co-energy spline alone or with four tilt splines and the "
                         "tilt range")
    head = [n, 0.0 if tilt is None else 1.0, *(tilt or (0.0,) * 5)]
    offsets = np.cumsum([0] + [t.size for t in spline_tables[:-1]]) + _PACK_HEADER + n
    return np.concatenate([head, offsets, *spline_tables])


@numba.njit(cache=True, inline="always")
def spline_jet(tables, off, ic, s):
    """(W, W_i, W_ii, W_s, W_is, W_iis) of the spline table at ``off`` at (ic, s)."""
    n_i, n_s = int(tables[off]), int(tables[off + 1])
    b_i = off + _HEADER
    b_s = b_i + n_i + 1
    patches = b_s + n_s + 1
    j, m = _interval(tables[b_i:b_i + n_i + 1], ic), _interval(tables[b_s:b_s + n_s + 1], s)
    u, v = ic - tables[b_i + j], s - tables[b_s + m]
    base = patches + (j * n_s + m) * 16
    # g_a(v) = Σ_b P[a, b] v^b and its v-derivative, then Horner in u for Σ_a g_a u^a
    # and its first two u-derivatives (p2, q2: half the second).
    p0 = p1 = p2 = q0 = q1 = q2 = 0.0
    for a in range(3, -1, -1):
        r = base + 4 * a
        g = ((tables[r + 3] * v + tables[r + 2]) * v + tables[r + 1]) * v + tables[r]
        gv = (3.0 * tables[r + 3] * v + 2.0 * tables[r + 2]) * v + tables[r + 1]
        p2 = p2 * u + p1
        p1 = p1 * u + p0
        p0 = p0 * u + g
        q2 = q2 * u + q1
        q1 = q1 * u + q0
        q0 = q0 * u + gv
    return p0, p1, 2.0 * p2, q0, q1, 2.0 * q2


@numba.njit(cache=True, inline="always")
def _phi4(u):
    """φ4(u) = u⁴ for |u| <= 1, continued quadratically (C²) beyond; and its two derivatives."""
    a = abs(u)
    if a <= 1.0:
        return u ** 4, 4.0 * u ** 3, 12.0 * u * u
    d = a - 1.0
    sg = 1.0 if u > 0.0 else -1.0
    return 1.0 + 4.0 * d + 6.0 * d * d, sg * (4.0 + 12.0 * d), 12.0


@numba.njit(cache=True, inline="always")
def _tilt_terms(theta, radius, fraction, cap, g, s_y, A, B):
    """One tilt axis's term C = A φ2(u) + B φ4(u) (A, B: spline jets), u = θ/θ_max(g):
    its contributions to W', W'_i, W'_ii, W'_y, W'_iy, W'_iiy, and ∂W'/∂θ, ∂ψ/∂θ and their
    y-derivatives."""
    t = np.tanh(fraction * g / (2.0 * radius * cap))
    m = cap * t
    dm = fraction / (2.0 * radius) * (1.0 - t * t)
    u = theta / m
    u_t, u_y, u_ty = 1.0 / m, -u * dm / m, -dm / (m * m)
    f2, f2u, f2uu = u * u, 2.0 * u, 2.0
    f4, f4u, f4uu = _phi4(u)
    cu = A[0] * f2u + B[0] * f4u
    ciu = A[1] * f2u + B[1] * f4u
    csu = A[3] * f2u + B[3] * f4u
    cisu = A[4] * f2u + B[4] * f4u
    cuu = A[0] * f2uu + B[0] * f4uu
    ciuu = A[1] * f2uu + B[1] * f4uu
    return (A[0] * f2 + B[0] * f4,
            A[1] * f2 + B[1] * f4,
            A[2] * f2 + B[2] * f4,
            (A[3] * f2 + B[3] * f4) * s_y + cu * u_y,
            (A[4] * f2 + B[4] * f4) * s_y + ciu * u_y,
            (A[5] * f2 + B[5] * f4) * s_y
            + (A[2] * f2u + B[2] * f4u) * u_y,
            cu * u_t, ciu * u_t,
            (csu * s_y + cuu * u_y) * u_t + cu * u_ty,
            (cisu * s_y + ciuu * u_y) * u_t + ciu * u_ty)


@numba.njit(cache=True, inline="always")
def combine(i, gap, alpha, gamma, w0, a_pitch, b_pitch, a_roll, b_roll, tables, row, out):
    """The model's outputs for one pad from its splines' jets (:func:`spline_jet`) at the
    clipped (i, s): writes out[row] in the compiled EM kernels' layout (see the module
    docstring). Without moments (tables[1] = 0) the tilt jets are not read."""
    first = _PACK_HEADER + int(tables[0])
    y_min, y_max, shift = tables[first + 3], tables[first + 4], tables[first + 5]
    y = min(max(gap, y_min), y_max)
    s_y = 1.0 / (y + shift)
    below = min(gap - y_min, 0.0)
    w, wi, wii = w0[0], w0[1], w0[2]
    wy, wiy, wiiy = w0[3] * s_y, w0[4] * s_y, w0[5] * s_y
    # roll (α) and pitch (γ): ∂W'/∂θ, ∂ψ/∂θ with their y-derivatives
    # (an axis at zero angle contributes exactly zero: every term has a factor u or u_y)
    m_a = mi_a = my_a = miy_a = m_g = mi_g = my_g = miy_g = 0.0
    g = y + tables[6]
    if tables[1] > 0.0 and alpha != 0.0:
        c, ci, cii, cy, ciy, ciiy, m_a, mi_a, my_a, miy_a = _tilt_terms(
            alpha, tables[3], tables[4], tables[5], g, s_y, a_roll, b_roll)
        w, wi, wii, wy, wiy, wiiy = w + c, wi + ci, wii + cii, wy + cy, wiy + ciy, wiiy + ciiy
    if tables[1] > 0.0 and gamma != 0.0:
        c, ci, cii, cy, ciy, ciiy, m_g, mi_g, my_g, miy_g = _tilt_terms(
            gamma, tables[2], tables[4], tables[5], g, s_y, a_pitch, b_pitch)
        w, wi, wii, wy, wiy, wiiy = w + c, wi + ci, wii + cii, wy + cy, wiy + ciy, wiiy + ciiy
    for k in range(out.shape[1]):
        out[row, k] = 0.0
    coenergy = w + wy * below
    psi = wi + wiy * below
    out[row, 0] = psi
    out[row, 1] = wii + wiiy * below
    out[row, 3] = wiy
    out[row, 5] = mi_a + miy_a * below
    out[row, 7] = mi_g + miy_g * below
    out[row, 9] = wy
    out[row, 11] = m_a + my_a * below
    out[row, 13] = m_g + my_g * below
    out[row, 14] = i * psi - coenergy
    out[row, 15] = coenergy


@numba.njit(cache=True, inline="always")
def flux_map_packed(current, pose, params, tables, guess, out):
    """The flux_map model over n pads (see the module docstring). params (n, 1): unused
    (identical pads); tables: :func:`pack_tables`."""
    n_spl = int(tables[0])
    first = _PACK_HEADER + n_spl
    i_max, y_min, y_max, shift = tables[first + 2], tables[first + 3], tables[first + 4], \
        tables[first + 5]
    for p in range(current.shape[0]):
        i = current[p]
        ic = min(max(i, -i_max), i_max)
        gap = pose[p, 1]
        s = np.log(min(max(gap, y_min), y_max) + shift)
        w0 = spline_jet(tables, first, ic, s)
        alpha, gamma = (pose[p, 3], pose[p, 5]) if n_spl > 1 else (0.0, 0.0)
        a_pitch = b_pitch = a_roll = b_roll = w0  # not read at zero angle
        if gamma != 0.0:
            a_pitch = spline_jet(tables, int(tables[_PACK_HEADER + 1]), ic, s)
            b_pitch = spline_jet(tables, int(tables[_PACK_HEADER + 2]), ic, s)
        if alpha != 0.0:
            a_roll = spline_jet(tables, int(tables[_PACK_HEADER + 3]), ic, s)
            b_roll = spline_jet(tables, int(tables[_PACK_HEADER + 4]), ic, s)
        combine(i, gap, alpha, gamma, w0, a_pitch, b_pitch, a_roll, b_roll, tables, p, out)
