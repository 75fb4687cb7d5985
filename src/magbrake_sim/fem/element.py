"""Lowest-order hexahedral edge (Nédélec first kind) element and the trilinear geometry map.

Reference cell [0, 1]^3. Local edges: 0-3 along ξ at (η, ζ) = (b, c) in the order
(0,0), (1,0), (0,1), (1,1); 4-7 along η at (ξ, ζ) = (a, c); 8-11 along ζ at (ξ, η) = (a, b).
The degree of freedom is the line integral of A along the edge, oriented along +ξ, +η, +ζ,
which matches the mesh's global orientation (towards increasing index).
Physical fields by the covariant Piola map: N = J^-T N̂, curl N = J curl̂ N̂ / det J.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from .cell_kernels import cell_curls

__all__ = ["gauss_points", "ref_curls", "jacobians", "CellBasis", "map_points", "physical_curls",
           "physical_curls_reference"]

_G = 0.5 - 0.5 / np.sqrt(3.0)  # 2-point Gauss abscissae on [0, 1]: _G and 1 - _G


@functools.lru_cache(maxsize=4)
def gauss_points(n_dim: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """2-point Gauss rule per direction on [0, 1]^n_dim: points (q, n_dim), weights (q,)
    (cached: read-only arrays)."""
    g = np.array([_G, 1.0 - _G])
    grids = np.meshgrid(*([g] * n_dim), indexing="ij")
    pts = np.stack([m.ravel("F") for m in grids], axis=1)
    w = np.full(len(pts), 0.5 ** n_dim)
    pts.flags.writeable = w.flags.writeable = False
    return pts, w


def _lin(t, s):
    return t if s else 1.0 - t


def _dlin(s):
    return 1.0 if s else -1.0


def ref_curls(points: np.ndarray) -> np.ndarray:
    """curl̂ N̂ of the 12 edge functions at reference points: (q, 12, 3)."""
    xi, eta, zeta = points[:, 0], points[:, 1], points[:, 2]
    out = np.zeros((len(points), 12, 3))
    for n, (b, c) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
        # x-edge: N̂ = Lb(η) Lc(ζ) ê_ξ
        out[:, n, 1] = _lin(eta, b) * _dlin(c)
        out[:, n, 2] = -_dlin(b) * _lin(zeta, c)
        # y-edge: N̂ = La(ξ) Lc(ζ) ê_η, with a = b here
        a = b
        out[:, 4 + n, 0] = -_lin(xi, a) * _dlin(c)
        out[:, 4 + n, 2] = _dlin(a) * _lin(zeta, c)
        # z-edge: N̂ = La(ξ) Lb(η) ê_ζ, with (a, b) = (b, c) of the loop
        a2, b2 = b, c
        out[:, 8 + n, 0] = _lin(xi, a2) * _dlin(b2)
        out[:, 8 + n, 1] = -_dlin(a2) * _lin(eta, b2)
    return out


def _shape(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear shape functions (q, 8) and their reference gradients (q, 8, 3)."""
    xi, eta, zeta = points[:, 0], points[:, 1], points[:, 2]
    phi = np.zeros((len(points), 8))
    grad = np.zeros((len(points), 8, 3))
    for c in (0, 1):
        for b in (0, 1):
            for a in (0, 1):
                n = a + 2 * b + 4 * c
                la, lb, lc = _lin(xi, a), _lin(eta, b), _lin(zeta, c)
                phi[:, n] = la * lb * lc
                grad[:, n, 0] = _dlin(a) * lb * lc
                grad[:, n, 1] = la * _dlin(b) * lc
                grad[:, n, 2] = la * lb * _dlin(c)
    return phi, grad


def map_points(corners: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Physical points (ne, q, 3) of reference points (q, 3) in cells with corners (ne, 8, 3)."""
    phi = _reference_tables(points)[2]
    return np.einsum("qn,eni->eqi", phi, corners)


def jacobians(corners: np.ndarray, points: np.ndarray) -> np.ndarray:
    """J[e, q, i, j] = ∂x_i/∂ξ_j (ne, q, 3, 3)."""
    grad = _reference_tables(points)[0]
    return np.einsum("qnj,eni->eqij", grad, corners)


def _check_det(det: np.ndarray) -> None:
    if np.any(det <= 0):
        raise ModelError(f"mesh: {int(np.sum(np.any(det <= 0, axis=1)))} inverted or "
                         f"degenerate cells (the pose moves the mesh too far; remesh)")


def physical_curls_reference(corners: np.ndarray,
                             points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """curl N (ne, q, 12, 3) and det J (ne, q) at reference points, by numpy broadcasting
    (the reference :func:`physical_curls` is tested against)."""
    J = jacobians(corners, points)
    det = np.linalg.det(J)
    _check_det(det)
    rc = ref_curls(points)  # (q, 12, 3)
    # J @ curl̂ for every cell and point at once (matmul beats einsum here)
    curls = np.matmul(J, np.swapaxes(rc, 1, 2)[None]).swapaxes(2, 3) / det[:, :, None, None]
    return np.ascontiguousarray(curls), det


_REFERENCE_TABLES: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _reference_tables(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(shape gradients (q, 8, 3), reference curls (q, 12, 3), shape functions (q, 8)) at
    ``points``, cached (a few point sets are used: the cells' Gauss points and the enclosure
    faces')."""
    key = np.ascontiguousarray(points, dtype=float).tobytes()
    if key not in _REFERENCE_TABLES:
        phi, grad = _shape(points)
        _REFERENCE_TABLES[key] = (np.ascontiguousarray(grad),
                                  np.ascontiguousarray(ref_curls(points)), phi)
    return _REFERENCE_TABLES[key]


def physical_curls(corners: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """curl N (ne, q, 12, 3) and det J (ne, q) at reference points (compiled loop,
    :func:`cell_kernels.cell_curls`; equal to :func:`physical_curls_reference` to round-off)."""
    grad, rc, _ = _reference_tables(points)
    ne, nq = corners.shape[0], points.shape[0]
    curls, det = np.empty((ne, nq, 12, 3)), np.empty((ne, nq))
    if ne and cell_curls(np.ascontiguousarray(corners, dtype=float), grad, rc, curls,
                         det) <= 0.0:
        _check_det(det)
    return curls, det


@dataclass
class CellBasis:
    """What every form needs at the 2x2x2 Gauss points of every cell, computed once."""

    curls: np.ndarray  # (ne, q, 12, 3) physical curl of the edge functions [1/m²]
    dx: np.ndarray  # (ne, q) |det J| w [m³]
    corners: np.ndarray  # (ne, 8, 3) cell corners [m]
    dofs: np.ndarray  # (ne, 12) global edge ids
    _points: np.ndarray | None = None

    @property
    def points(self) -> np.ndarray:
        """(ne, q, 3) physical quadrature points [m] (computed on first use)."""
        if self._points is None:
            self._points = map_points(self.corners, gauss_points()[0])
        return self._points

    @classmethod
    def from_mesh(cls, mesh, reference: "CellBasis | None" = None,
                  changed: np.ndarray | None = None) -> "CellBasis":
        """Basis of ``mesh``; with ``reference`` (same topology), only the ``changed`` cells'
        curls and volumes are recomputed (cells translated rigidly keep theirs)."""
        corners = mesh.nodes[mesh.cell_nodes()]
        pts, w = gauss_points()
        if reference is None or changed is None:
            curls, det = physical_curls(corners, pts)
            return cls(curls, det * w[None, :], corners, mesh.cell_edges())
        curls, dx = reference.curls.copy(), reference.dx.copy()
        if changed.size:
            c, det = physical_curls(corners[changed], pts)
            curls[changed], dx[changed] = c, det * w[None, :]
        return cls(curls, dx, corners, reference.dofs)

    def curl(self, a: np.ndarray) -> np.ndarray:
        """B = curl A at the quadrature points (ne, q, 3) for edge values a (n_edges,)."""
        ae = a[self.dofs][:, None, None, :]  # (ne, 1, 1, 12)
        return np.matmul(ae, self.curls)[:, :, 0, :]
