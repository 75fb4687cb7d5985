"""Assembly: the sparsity pattern of the gauged system is computed once per mesh
(:class:`Pattern`). The numpy forms (:func:`assemble_tangent`, :func:`assemble_vector`,
:meth:`MaterialLaw.evaluate`) vectorise over all cells and quadrature points and sum into the
pattern with ``np.bincount``; they are the reference for the compiled loops of
:mod:`cell_kernels` (:meth:`MaterialLaw.fields`, :func:`scatter_tangent_data`), which the
solver runs.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..materials import BHCurve
from .cell_kernels import VECTOR_ALL, VECTOR_NONE, cell_fields, scatter_tangent
from .element import CellBasis
from .geometry import Material

__all__ = ["Pattern", "MaterialLaw", "assemble_tangent", "assemble_vector",
           "scatter_tangent_data"]


@dataclass
class Pattern:
    """Map from element matrices (ne, 12, 12) to the CSR matrix over the free DOFs."""

    free_index: np.ndarray  # (n_edges,) index among free DOFs, -1 for fixed edges
    n_free: int
    keep: np.ndarray  # flat mask over (ne, 12, 12) of entries in free rows and columns
    inverse: np.ndarray  # position of each kept entry in the CSR data array
    indices: np.ndarray
    indptr: np.ndarray
    _positions: np.ndarray | None = field(default=None, repr=False)

    @property
    def positions(self) -> np.ndarray:
        """(ne, 12, 12) index of each element-matrix entry in the CSR data array (-1: a fixed
        row or column), for the compiled assembly."""
        if self._positions is None:
            pos = np.full(self.keep.size, -1, dtype=np.int64)
            pos[self.keep] = self.inverse
            self._positions = pos.reshape(-1, 12, 12)
        return self._positions

    def csr(self, data: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n_free, self.n_free))

    @classmethod
    def build(cls, dofs: np.ndarray, free: np.ndarray,
              order: np.ndarray | None = None) -> "Pattern":
        """``order``: a fill-reducing order of the free edges (positions among them); the free
        DOFs are numbered in it, so matrices come out already permuted."""
        free_index = np.full(free.size, -1, dtype=np.int64)
        rank = np.arange(int(free.sum()))
        if order is not None:
            rank = np.empty_like(rank)
            rank[order] = np.arange(order.size)
        free_index[np.nonzero(free)[0]] = rank
        n = int(free.sum())
        loc = free_index[dofs]  # (ne, 12)
        rows = np.repeat(loc[:, :, None], 12, axis=2).ravel()
        cols = np.repeat(loc[:, None, :], 12, axis=1).ravel()
        keep = (rows >= 0) & (cols >= 0)
        key = rows[keep] * n + cols[keep]
        uniq, inverse = np.unique(key, return_inverse=True)
        r, c = uniq // n, uniq % n
        indptr = np.concatenate([[0], np.cumsum(np.bincount(r, minlength=n))])
        return cls(free_index, n, keep, inverse, c.astype(np.int32), indptr.astype(np.int32))

    def matrix(self, element_matrices: np.ndarray) -> sp.csr_matrix:
        data = np.bincount(self.inverse, weights=element_matrices.ravel()[self.keep],
                           minlength=self.indices.size)
        return self.csr(data)

    def vector(self, element_vectors: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        """Sum (ne, 12) element vectors into the free DOFs."""
        loc = self.free_index[dofs].ravel()
        ok = loc >= 0
        return np.bincount(loc[ok], weights=element_vectors.ravel()[ok], minlength=self.n_free)


class MaterialLaw:
    """H(B), its tangent and the energy density at every quadrature point of every cell."""

    def __init__(self, materials: list[Material], cell_material: np.ndarray, n_points: int):
        nu = np.array([m.nu_reference if m.kind != "nonlinear" else 0.0 for m in materials])
        self.nu_const = np.repeat(nu[cell_material][:, None], n_points, axis=1)  # (ne, q)
        # (B-H curve, its cells) of each nonlinear material that has cells (Material checks
        # that a nonlinear one has a curve)
        self.nonlinear: list[tuple[BHCurve, np.ndarray]] = []
        for k, m in enumerate(materials):
            cells = np.nonzero(cell_material == k)[0]
            if m.kind == "nonlinear" and m.bh is not None and cells.size:
                self.nonlinear.append((m.bh, cells))
        self.is_linear = not self.nonlinear
        # the compiled loops' view: per cell ν (linear) or the index of its B-H curve, whose
        # tables are concatenated
        self.cell_nu = np.ascontiguousarray(nu[cell_material], dtype=float)
        self.cell_curve = np.full(cell_material.size, -1, dtype=np.int64)
        tables = [np.zeros(0)] * 4
        offsets = [0]
        for c, (bh, cells) in enumerate(self.nonlinear):
            self.cell_curve[cells] = c
            tables = [np.concatenate([t, v]) for t, v in zip(tables, bh.tables(), strict=True)]
            offsets.append(offsets[-1] + bh.nodes_b.size)
        self.curve_offsets = np.array(offsets, dtype=np.int64)
        self.curve_tables = tuple(np.ascontiguousarray(t) for t in tables)
        self.linear_cells = np.nonzero(self.cell_curve < 0)[0]
        self.nonlinear_cells = np.nonzero(self.cell_curve >= 0)[0]
        self.n_points = n_points

    def fields(self, basis: CellBasis, cells: np.ndarray, a_free: np.ndarray,
               free_index: np.ndarray, vector: np.ndarray | None = None,
               vector_cells: int = VECTOR_ALL
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
        """Compiled: B (nk, q, 3), ν, extra, w (nk, q) of the listed cells and Σ w dV [J];
        with ``vector`` (free DOFs), subtracts the ∫ H · curl N dV of the cells that
        ``vector_cells`` selects (cell_kernels.VECTOR_*) from it in place. The same numbers as
        :meth:`evaluate` on ``basis.curl`` and :func:`assemble_vector`."""
        nk, nq = cells.size, basis.dx.shape[1]
        B = np.empty((nk, nq, 3))
        nu, extra, w = np.empty((nk, nq)), np.empty((nk, nq)), np.empty((nk, nq))
        energy = cell_fields(cells, a_free, free_index, basis.dofs, basis.curls, basis.dx,
                             self.cell_nu, self.cell_curve, self.curve_offsets,
                             *self.curve_tables, B, nu, extra, w,
                             vector if vector is not None else np.zeros(0),
                             vector_cells if vector is not None else VECTOR_NONE)
        return B, nu, extra, w, float(energy)

    def evaluate(self, B: np.ndarray):
        """Return (nu, dnu_extra, energy): H = nu B, tangent = nu I + extra b̂ b̂ᵀ, w [J/m³].

        ``extra = dH/d|B| - H/|B|`` (zero for linear materials).
        """
        b2 = np.einsum("eqi,eqi->eq", B, B)
        nu = self.nu_const.copy()
        extra = np.zeros_like(nu)
        energy = 0.5 * nu * b2
        for bh, cells in self.nonlinear:
            bmag = np.sqrt(b2[cells]).ravel()
            h, dh, w = bh.evaluate(bmag)
            small = bmag < 1e-12
            safe = np.where(small, 1.0, bmag)
            nu_c = np.where(small, bh.slopes[0], h / safe)
            nu[cells] = nu_c.reshape(-1, nu.shape[1])
            extra[cells] = np.where(small, 0.0, dh - nu_c).reshape(-1, nu.shape[1])
            energy[cells] = w.reshape(-1, nu.shape[1])
        return nu, extra, energy


def assemble_tangent(basis: CellBasis, nu: np.ndarray, extra: np.ndarray | None,
                     B: np.ndarray | None) -> np.ndarray:
    """Element tangent matrices (ne, 12, 12): ∫ curl N_a · (ν I + extra b̂ b̂ᵀ) curl N_b."""
    C = basis.curls
    ne, nq = C.shape[:2]
    # K_e = Xᵀ X with X the (q·3, 12) stack of √(ν dx) curl N: one small matmul per cell
    X = (C * np.sqrt(nu * basis.dx)[:, :, None, None]).transpose(0, 2, 1, 3).reshape(ne, 12, -1)
    K = np.matmul(X, X.transpose(0, 2, 1))
    if extra is not None and B is not None:
        cells = np.nonzero(np.any(extra != 0.0, axis=1))[0]
        if cells.size:
            b = B[cells]
            bn = np.linalg.norm(b, axis=2, keepdims=True)
            bhat = b / np.where(bn > 0, bn, 1.0)
            Cb = np.matmul(C[cells], bhat[..., None])[..., 0]  # (nc, q, 12): curl N · b̂
            w = extra[cells] * basis.dx[cells]
            K[cells] += np.matmul(Cb.transpose(0, 2, 1) * w[:, None, :], Cb)
    return K


def assemble_vector(basis: CellBasis, field_q: np.ndarray) -> np.ndarray:
    """Element vectors (ne, 12): ∫ field · curl N_a (field at the points, (ne, q, 3))."""
    weighted = (field_q * basis.dx[:, :, None])[:, :, :, None]  # (ne, q, 3, 1)
    return np.matmul(basis.curls, weighted)[..., 0].sum(axis=1)


def scatter_tangent_data(basis: CellBasis, pattern: Pattern, cells: np.ndarray,
                         nu: np.ndarray, extra: np.ndarray, B: np.ndarray,
                         data: np.ndarray) -> np.ndarray:
    """Compiled: adds the element tangents of ``cells`` (ν, extra (ne, q), B (ne, q, 3) of
    every cell) into the CSR data array ``data`` of ``pattern``; the same sums as
    :func:`assemble_tangent` then :meth:`Pattern.matrix`."""
    scatter_tangent(cells, basis.curls, basis.dx, nu, extra, B, pattern.positions, data)
    return data
