"""Compiled (numba) cell loops: the same sums as the numpy forms of :mod:`element` and
:mod:`assembly`, fused so that no (cells, points, 12, 3) temporaries are built.

- :func:`cell_curls`: Jacobians, det J and the covariant Piola curls of a set of cells
  (numpy reference: ``element.physical_curls_reference``).
- :func:`cell_fields`: per listed cell, B = curl A at its points, the material law (linear ν,
  or the B-H curve through the same compiled :func:`magbrake_sim.materials.bh_scalar` that
  ``BHCurve.evaluate`` runs), and the element vectors ∫ H · curl N dV subtracted from a
  free-DOF vector (numpy reference: ``CellBasis.curl``, ``MaterialLaw.evaluate``,
  ``assemble_vector``).
- :func:`scatter_tangent`: element tangents ∫ curl N_a · (ν I + extra b̂ b̂ᵀ) curl N_b dV of
  the listed cells summed straight into the CSR data array of the cached pattern (numpy
  reference: ``assemble_tangent`` + ``Pattern.matrix``).
- :func:`face_stress`: the Maxwell stress force and moment (and their derivative along δA)
  on one enclosure face plane with its symmetry images (numpy reference:
  ``post.maxwell_force_and_derivative(compiled=False)``).
test/fem/test_kernels.py checks each against its reference to 1e-12 (round-off).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..materials import bh_scalar

__all__ = ["cell_curls", "cell_fields", "scatter_tangent", "face_stress", "VECTOR_NONE",
           "VECTOR_ALL", "VECTOR_NONLINEAR"]

SMALL_B_T = 1e-12  # |B| below this: ν is the curve's initial slope (as MaterialLaw.evaluate)
VECTOR_NONE, VECTOR_ALL, VECTOR_NONLINEAR = 0, 1, 2  # cell_fields: whose element vectors


@numba.njit(cache=True)
def cell_curls(corners, shape_grad, ref_curls, curls, det):
    """curls[e, q] (12, 3) and det[e, q] of cells with ``corners`` (ne, 8, 3) at reference
    points with trilinear shape gradients ``shape_grad`` (q, 8, 3) and reference curls
    ``ref_curls`` (q, 12, 3). Returns the smallest det J (≤ 0: an inverted cell)."""
    ne, nq = corners.shape[0], shape_grad.shape[0]
    J = np.empty((3, 3))
    smallest = np.inf
    for e in range(ne):
        for q in range(nq):
            for i in range(3):
                for j in range(3):
                    s = 0.0
                    for n in range(8):
                        s += shape_grad[q, n, j] * corners[e, n, i]
                    J[i, j] = s
            d = (J[0, 0] * (J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1])
                 - J[0, 1] * (J[1, 0] * J[2, 2] - J[1, 2] * J[2, 0])
                 + J[0, 2] * (J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]))
            det[e, q] = d
            smallest = min(smallest, d)
            for a in range(12):
                for i in range(3):
                    curls[e, q, a, i] = (J[i, 0] * ref_curls[q, a, 0] + J[i, 1] * ref_curls[q, a, 1]
                                         + J[i, 2] * ref_curls[q, a, 2]) / d
    return smallest


@numba.njit(cache=True)
def cell_fields(cells, a_free, free_index, dofs, curls, dx, cell_nu, cell_curve, curve_offsets,
                nodes_b, nodes_h, slopes, energy_at_nodes, B, nu, extra, w, vector, vector_cells):
    """For each listed cell e = cells[k]: B (row k of ``B``, (nk, q, 3)) from the free-DOF
    values ``a_free`` (fixed edges are zero), ν, extra = dH/d|B| - ν and the energy density w
    (rows k of ``nu``, ``extra``, ``w``); subtracts ∫ H · curl N_a dV from ``vector`` at the
    free DOFs for the listed cells if ``vector_cells`` is VECTOR_ALL, for those with a B-H
    curve if VECTOR_NONLINEAR, for none if VECTOR_NONE. ``cell_curve[e]`` < 0: linear with
    ν = cell_nu[e], else the B-H curve whose tables are ``[curve_offsets[c],
    curve_offsets[c + 1])``. Returns Σ w dV over the listed cells [J] (summed from the
    positive energy densities: no cancellation, unlike ½ aᵀ K a)."""
    nq = dx.shape[1]
    ae = np.empty(12)
    ve = np.empty(12)
    energy = 0.0
    for k in range(cells.shape[0]):
        e = cells[k]
        for a in range(12):
            i = free_index[dofs[e, a]]
            ae[a] = a_free[i] if i >= 0 else 0.0
            ve[a] = 0.0
        c = cell_curve[e]
        with_vector = vector_cells == VECTOR_ALL or (vector_cells == VECTOR_NONLINEAR and c >= 0)
        for q in range(nq):
            b0 = 0.0
            b1 = 0.0
            b2 = 0.0
            for a in range(12):
                b0 += ae[a] * curls[e, q, a, 0]
                b1 += ae[a] * curls[e, q, a, 1]
                b2 += ae[a] * curls[e, q, a, 2]
            B[k, q, 0] = b0
            B[k, q, 1] = b1
            B[k, q, 2] = b2
            bb = b0 * b0 + b1 * b1 + b2 * b2
            if c < 0:
                n = cell_nu[e]
                x = 0.0
                wq = 0.5 * n * bb
            else:
                lo, hi = curve_offsets[c], curve_offsets[c + 1]
                bm = math.sqrt(bb)
                h, dh, wq = bh_scalar(bm, nodes_b[lo:hi], nodes_h[lo:hi], slopes[lo:hi],
                                      energy_at_nodes[lo:hi])
                if bm < SMALL_B_T:
                    n = slopes[lo]
                    x = 0.0
                else:
                    n = h / bm
                    x = dh - n
            nu[k, q] = n
            extra[k, q] = x
            w[k, q] = wq
            energy += wq * dx[e, q]
            if with_vector:
                s = n * dx[e, q]
                for a in range(12):
                    ve[a] += s * (curls[e, q, a, 0] * b0 + curls[e, q, a, 1] * b1
                                  + curls[e, q, a, 2] * b2)
        if with_vector:
            for a in range(12):
                i = free_index[dofs[e, a]]
                if i >= 0:
                    vector[i] -= ve[a]
    return energy


@numba.njit(cache=True)
def scatter_tangent(cells, curls, dx, nu, extra, B, positions, data):
    """Adds the element tangents of the listed cells e (ν, extra (ne, q) and B (ne, q, 3) of
    every cell, rows e used) into ``data`` at ``positions[e, a, b]`` (the CSR data index of
    the entry, -1 when its row or column is fixed)."""
    nq = dx.shape[1]
    K = np.empty((12, 12))
    cb = np.empty(12)
    for k in range(cells.shape[0]):
        e = cells[k]
        K[:, :] = 0.0
        for q in range(nq):
            s = nu[e, q] * dx[e, q]
            x = extra[e, q] * dx[e, q]
            if x != 0.0:
                b0, b1, b2 = B[e, q, 0], B[e, q, 1], B[e, q, 2]
                bn = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
                if bn > 0.0:
                    b0, b1, b2 = b0 / bn, b1 / bn, b2 / bn
                for a in range(12):
                    cb[a] = curls[e, q, a, 0] * b0 + curls[e, q, a, 1] * b1 + curls[e, q, a, 2] * b2
            for a in range(12):
                ca0, ca1, ca2 = curls[e, q, a, 0], curls[e, q, a, 1], curls[e, q, a, 2]
                for b in range(a, 12):
                    v = s * (ca0 * curls[e, q, b, 0] + ca1 * curls[e, q, b, 1]
                             + ca2 * curls[e, q, b, 2])
                    if x != 0.0:
                        v += x * cb[a] * cb[b]
                    K[a, b] += v
        for a in range(12):
            for b in range(12):
                p = positions[e, a, b]
                if p >= 0:
                    data[p] += K[a, b] if a <= b else K[b, a]


@numba.njit(cache=True)
def face_stress(curls, edges, nda, points, a_free, d_free, free_index, image_signs,
                image_offsets, ref, with_derivative, out):
    """Maxwell stress on one enclosure face plane, summed over its symmetry images.

    B at each face point is the average of the two cells' curls (``curls`` (2, nf, q, 12, 3),
    ``edges`` (2, nf, 12)) of the free-DOF values ``a_free`` (δB of ``d_free`` likewise);
    T n dA = (B (B·n dA) - ½ |B|² n dA) / μ0 and its derivative along δA. Each image maps a
    point p to s ∘ p + o and a traction t to s ∘ t (``image_signs``, ``image_offsets``
    (n_images, 3); the first is the identity). Adds force, moment about ``ref``, and their
    derivatives to ``out`` (4, 3)."""
    nf, nq = curls.shape[1], curls.shape[2]
    inv_mu0 = 1.0 / (4e-7 * np.pi)
    ae = np.empty((2, 12))
    de = np.empty((2, 12))
    B = np.empty(3)
    dB = np.empty(3)
    t = np.empty((2, 3))
    for f in range(nf):
        for s in range(2):
            for a in range(12):
                i = free_index[edges[s, f, a]]
                ae[s, a] = a_free[i] if i >= 0 else 0.0
                de[s, a] = d_free[i] if (i >= 0 and with_derivative) else 0.0
        for q in range(nq):
            for c in range(3):
                b = 0.0
                db = 0.0
                for s in range(2):
                    for a in range(12):
                        b += curls[s, f, q, a, c] * ae[s, a]
                        db += curls[s, f, q, a, c] * de[s, a]
                B[c] = 0.5 * b
                dB[c] = 0.5 * db
            n = f * nq + q
            bn = B[0] * nda[n, 0] + B[1] * nda[n, 1] + B[2] * nda[n, 2]
            dbn = dB[0] * nda[n, 0] + dB[1] * nda[n, 1] + dB[2] * nda[n, 2]
            bb = B[0] * B[0] + B[1] * B[1] + B[2] * B[2]
            bdb = B[0] * dB[0] + B[1] * dB[1] + B[2] * dB[2]
            for c in range(3):
                t[0, c] = (B[c] * bn - 0.5 * bb * nda[n, c]) * inv_mu0
                t[1, c] = (dB[c] * bn + B[c] * dbn - bdb * nda[n, c]) * inv_mu0
            for m in range(image_signs.shape[0]):
                r0 = image_signs[m, 0] * points[n, 0] + image_offsets[m, 0] - ref[0]
                r1 = image_signs[m, 1] * points[n, 1] + image_offsets[m, 1] - ref[1]
                r2 = image_signs[m, 2] * points[n, 2] + image_offsets[m, 2] - ref[2]
                for k in range(2 if with_derivative else 1):
                    t0 = image_signs[m, 0] * t[k, 0]
                    t1 = image_signs[m, 1] * t[k, 1]
                    t2 = image_signs[m, 2] * t[k, 2]
                    out[2 * k, 0] += t0
                    out[2 * k, 1] += t1
                    out[2 * k, 2] += t2
                    out[2 * k + 1, 0] += r1 * t2 - r2 * t1
                    out[2 * k + 1, 1] += r2 * t0 - r0 * t2
                    out[2 * k + 1, 2] += r0 * t1 - r1 * t0
