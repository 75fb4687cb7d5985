"""Local refinement of the structured mesh: bricks split into 8 where regions ask for it, with
hanging-node constraints.

The cells of the structured mesh (:func:`mesh.build_mesh`) that overlap a refinement region
are split into 8 equal bricks, as many times as the region's ``levels``; a 2:1 balance then
splits further until bricks that touch (by a face, an edge or a corner) differ by at most one
level. Every brick (leaf) is a block of the structured grid subdivided 2^L times (L the deepest
level): an origin in that fine index space and a size of 2^(L - level) fine cells. Nodes and
edges are the leaves' corners and edges, numbered by keys of their fine indices (with nothing
refined the numbering is the structured mesh's). Element assembly stays element-wise over the
leaves.

Constraints. Edges and nodes of a finer brick that lie on a face or edge of a coarser brick
(without being its edges or corners) are not unknowns: the coarse brick's field fixes them. On
the lowest-order hexahedral edge element (DOF: the line integral along +axis) the component
along an axis is constant along it and bilinear across, so a segment of fraction f along axis
d at transverse position (τ1, τ2) of a coarse brick carries f Σ_bc L_b(τ1) L_c(τ2) a_bc of its
four d-edges (a half edge: 1/2 of the edge; a face's middle edge: 1/4 of the sum of the two
parallel edges); nodal (trilinear) functions likewise, with the trilinear weights. Chains
(a constraining edge itself hanging on a coarser brick) are composed from the coarsest bricks
down. ``constraint`` P maps the true edges to all edges (K_true = Pᵀ K P, f_true = Pᵀ f),
``node_constraint`` the true nodes to all nodes.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.ndimage import maximum_filter

from ..errors import ModelError
from .gauge import tree_edges
from .mesh import HexMesh, RefineRegion, subdivide_axis
from .ordering import nested_dissection_points

__all__ = ["RefinedMesh", "refine_mesh", "node_weights"]

_TOL_M = 1e-9  # a region must overlap a cell by more than this to refine it
# local corner n = a + 2 b + 4 c at (a, b, c); local edge 4 d + p1 + 2 p2 along axis d at
# transverse positions (p1, p2) on the axes _TRANSVERSE[d] (the order of element.py)
_CORNERS = np.array([[a, b, c] for c in (0, 1) for b in (0, 1) for a in (0, 1)])
_TRANSVERSE = {0: (1, 2), 1: (0, 2), 2: (0, 1)}


def _edge_offsets() -> tuple[np.ndarray, np.ndarray]:
    """(12, 3) start offsets (in cell sizes) and (12,) axes of the local edges."""
    starts, axes = [], []
    for d in range(3):
        t1, t2 = _TRANSVERSE[d]
        for p2 in (0, 1):
            for p1 in (0, 1):
                o = np.zeros(3, dtype=np.int64)
                o[t1], o[t2] = p1, p2
                starts.append(o)
                axes.append(d)
    return np.array(starts), np.array(axes)


_EDGE_START, _EDGE_AXIS = _edge_offsets()


def _lin(t: np.ndarray, side: int) -> np.ndarray:
    return t if side else 1.0 - t


def _blocks(field: np.ndarray, size: int) -> np.ndarray:
    """View of a fine-grid array as (X/size, size, Y/size, size, Z/size, size) blocks."""
    X, Y, Z = field.shape
    return field.reshape(X // size, size, Y // size, size, Z // size, size)


def _leaf_levels(target: np.ndarray, depth: int) -> np.ndarray:
    """Level of the leaf containing each fine cell, for the per-fine-cell target levels: a
    brick of level l is split where some fine cell in it asks for more than l."""
    level = np.zeros(target.shape, dtype=np.int8)
    for lv in range(depth):
        size = 2 ** (depth - lv)
        split = _blocks(target, size).max(axis=(1, 3, 5)) > lv
        _blocks(level, size)[...] += split[:, None, :, None, :, None]
    return level


class RefinedMesh:
    """A locally refined brick mesh with the interface of :class:`mesh.HexMesh` that assembly,
    the basis and post-processing use (nodes, cell nodes and edges, Dirichlet edges, cell
    materials, symmetry; ``coords`` and ``shape`` are the structured base mesh's) plus the
    constraints. Build with :func:`refine_mesh`."""

    def __init__(self, base: HexMesh, depth: int, origin: np.ndarray, level: np.ndarray,
                 base_cell: np.ndarray) -> None:
        self.base = base
        self.depth = depth
        self.origin = origin  # (ne, 3) fine index of each leaf's lowest corner
        self.level = level  # (ne,)
        self.base_cell = base_cell  # (ne,) the structured cell each leaf lies in
        self.coords = base.coords
        self.materials = base.materials
        self.symmetry = base.symmetry
        self.cell_material = base.cell_material[base_cell]
        n = 2 ** depth
        self.fine_shape = tuple(int(s) * n for s in base.shape)
        size = (2 ** (depth - level)).astype(np.int64)
        self.size = size
        X, Y, Z = self.fine_shape
        self._node_base = (X + 1, Y + 1)
        corners = origin[:, None, :] + size[:, None, None] * _CORNERS[None]  # (ne, 8, 3)
        keys, inverse = np.unique(self._node_key(corners.reshape(-1, 3)), return_inverse=True)
        self._node_keys = keys
        self._cell_nodes = inverse.reshape(-1, 8)
        self._cell_nodes.setflags(write=False)
        self.node_index = np.stack([keys % (X + 1), (keys // (X + 1)) % (Y + 1),
                                    keys // ((X + 1) * (Y + 1))], axis=1)
        fine = [subdivide_axis(c, n) for c in base.coords]
        self.nodes = np.ascontiguousarray(
            np.stack([fine[a][self.node_index[:, a]] for a in range(3)], axis=1))
        # edges: key (axis, length) first, then the start node's key (structured order at
        # depth 0: x-edges, y-edges, z-edges, each by its start node)
        starts = origin[:, None, :] + size[:, None, None] * _EDGE_START[None]  # (ne, 12, 3)
        n_keys = (X + 1) * (Y + 1) * (Z + 1)
        lengths = (depth - level)[:, None]
        ekey = ((_EDGE_AXIS[None, :] * (depth + 1) + lengths) * n_keys
                + self._node_key(starts.reshape(-1, 3)).reshape(-1, 12))
        ekeys, einv = np.unique(ekey.ravel(), return_inverse=True)
        self._cell_edges = einv.reshape(-1, 12)
        self._cell_edges.setflags(write=False)
        self.edge_axis = (ekeys // n_keys) // (depth + 1)
        self.edge_length = 2 ** ((ekeys // n_keys) % (depth + 1))  # in fine cells
        start_key = ekeys % n_keys
        self.edge_start = self.node_index[np.searchsorted(keys, start_key)]
        end = self.edge_start.copy()
        end[np.arange(len(end)), self.edge_axis] += self.edge_length
        self._edge_nodes = np.stack([np.searchsorted(keys, start_key),
                                     np.searchsorted(keys, self._node_key(end))], axis=1)
        self.dirichlet_edges = self._dirichlet()
        self._leaf_field = self._fine_leaf_field()
        self.constraint, self.true_edges = self._edge_constraints()
        self.node_constraint, self.true_nodes = self._node_constraints()

    # --- the HexMesh interface -----------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        """The structured base mesh's shape (cells of the unrefined grid)."""
        return self.base.shape

    @property
    def n_cells(self) -> int:
        return int(self.origin.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self._edge_nodes.shape[0])

    def cell_nodes(self) -> np.ndarray:
        return self._cell_nodes

    def cell_edges(self) -> np.ndarray:
        return self._cell_edges

    def edge_nodes(self) -> np.ndarray:
        return self._edge_nodes

    def plane_index(self, axis: int, value: float) -> int:
        return self.base.plane_index(axis, value)

    def with_nodes(self, nodes: np.ndarray) -> "RefinedMesh":
        """Same topology and constraints, moved nodes (a moved brick stays trilinear; its
        hanging nodes move with the weights of the motion, which are trilinear too)."""
        out = RefinedMesh.__new__(RefinedMesh)
        out.__dict__.update(self.__dict__)
        out.nodes = np.ascontiguousarray(nodes, dtype=float)
        return out

    # --- construction --------------------------------------------------------------------
    def _node_key(self, idx: np.ndarray) -> np.ndarray:
        bx, by = self._node_base
        return idx[..., 0] + bx * (idx[..., 1] + by * idx[..., 2])

    def _dirichlet(self) -> np.ndarray:
        """Edges tangential to the far boundary and to flux_tangent symmetry planes (as
        :func:`mesh._dirichlet_edges`)."""
        natural = {s.axis for s in self.symmetry if s.kind == "flux_normal"}
        mask = np.zeros(self.n_edges, dtype=bool)
        for axis in range(3):
            along = self.edge_axis != axis
            mask |= along & (self.edge_start[:, axis] == self.fine_shape[axis])
            if axis not in natural:
                mask |= along & (self.edge_start[:, axis] == 0)
        return mask

    def _fine_leaf_field(self) -> np.ndarray:
        """The leaf containing each fine cell (int32, the fine grid's shape)."""
        out = np.empty(self.fine_shape, dtype=np.int32)
        for lv in np.unique(self.level):
            size = 2 ** (self.depth - int(lv))
            ids = np.nonzero(self.level == lv)[0]
            b = self.origin[ids] // size
            _blocks(out, size)[b[:, 0], :, b[:, 1], :, b[:, 2], :] = \
                ids[:, None, None, None].astype(np.int32)
        return out

    def _largest_leaf(self, points: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """For fine indices ``points`` (m, 3): the largest leaf among the fine cells at
        ``points + offsets[k]`` inside the grid (-1 if none)."""
        best = np.full(len(points), -1, dtype=np.int64)
        best_size = np.zeros(len(points), dtype=np.int64)
        shape = np.array(self.fine_shape)
        for o in offsets:
            c = points + o
            ok = np.all((c >= 0) & (c < shape), axis=1)
            leaf = np.full(len(points), -1, dtype=np.int64)
            leaf[ok] = self._leaf_field[c[ok, 0], c[ok, 1], c[ok, 2]]
            size = np.where(leaf >= 0, self.size[np.maximum(leaf, 0)], 0)
            better = size > best_size
            best[better], best_size[better] = leaf[better], size[better]
        return best

    @staticmethod
    def _compose(n: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray,
                 group: np.ndarray) -> sp.csr_matrix:
        """The constraint matrix (n x n, identity on the free entries) with the constrained
        entries ``rows`` expressed by ``vals`` on ``cols``, composed from the coarsest
        constraints (``group``: the constraining brick's size per entry of rows) down."""
        A = sp.identity(n, format="csr")
        for g in np.unique(group)[::-1]:
            sel = group == g
            r = rows[sel]
            hanging = np.unique(r)
            keep = np.ones(n)
            keep[hanging] = 0.0
            T = sp.diags(keep, format="csr") + sp.csr_matrix((vals[sel], (r, cols[sel])),
                                                              shape=(n, n))
            A = sp.csr_matrix(T @ A)
        A.eliminate_zeros()
        return A

    def _edge_constraints(self) -> tuple[sp.csr_matrix, np.ndarray]:
        n = self.n_edges
        hanging = np.zeros(n, dtype=bool)
        rows, cols, vals, group = [], [], [], []
        for d in range(3):
            ids = np.nonzero(self.edge_axis == d)[0]
            t1, t2 = _TRANSVERSE[d]
            offsets = np.zeros((4, 3), dtype=np.int64)
            for k, (o1, o2) in enumerate(((-1, -1), (0, -1), (-1, 0), (0, 0))):
                offsets[k, t1], offsets[k, t2] = o1, o2
            leaf = self._largest_leaf(self.edge_start[ids], offsets)
            size = self.size[leaf]
            on = size > self.edge_length[ids]
            ids, leaf, size = ids[on], leaf[on], size[on]
            hanging[ids] = True
            rel = (self.edge_start[ids] - self.origin[leaf]) / size[:, None]
            frac = self.edge_length[ids] / size
            for p2 in (0, 1):
                for p1 in (0, 1):
                    w = frac * _lin(rel[:, t1], p1) * _lin(rel[:, t2], p2)
                    nz = w != 0.0
                    rows.append(ids[nz])
                    cols.append(self._cell_edges[leaf[nz], 4 * d + p1 + 2 * p2])
                    vals.append(w[nz])
                    group.append(size[nz])
        A = self._compose(n, *(np.concatenate(v) if v else np.zeros(0) for v in
                               (rows, cols, vals, group)))
        true = np.nonzero(~hanging)[0]
        return self._true_columns(A, true, hanging, "edge"), true

    def _node_constraints(self) -> tuple[sp.csr_matrix, np.ndarray]:
        n = len(self.nodes)
        offsets = -_CORNERS[::-1].astype(np.int64)  # the 8 fine cells around a node
        leaf = self._largest_leaf(self.node_index, offsets)
        size = self.size[leaf]
        rel = self.node_index - self.origin[leaf]
        hanging = np.any((rel != 0) & (rel != size[:, None]), axis=1)
        ids = np.nonzero(hanging)[0]
        leaf, size = leaf[ids], size[ids]
        t = rel[ids] / size[:, None]
        rows, cols, vals, group = [], [], [], []
        for k, (a, b, c) in enumerate(_CORNERS):
            w = _lin(t[:, 0], a) * _lin(t[:, 1], b) * _lin(t[:, 2], c)
            nz = w != 0.0
            rows.append(ids[nz])
            cols.append(self._cell_nodes[leaf[nz], k])
            vals.append(w[nz])
            group.append(size[nz])
        A = self._compose(n, *(np.concatenate(v) for v in (rows, cols, vals, group)))
        true = np.nonzero(~hanging)[0]
        return self._true_columns(A, true, hanging, "node"), true

    @staticmethod
    def _true_columns(A: sp.csr_matrix, true: np.ndarray, hanging: np.ndarray,
                      what: str) -> sp.csr_matrix:
        if A[:, np.nonzero(hanging)[0]].nnz:
            raise ModelError(f"refined mesh: a hanging {what} is constrained to another "
                             f"hanging {what} (the constraints do not resolve)")
        return sp.csr_matrix(A[:, true])

    # --- unknowns ------------------------------------------------------------------------
    def boundary_nodes(self) -> np.ndarray:
        """Nodes on an edge of the Dirichlet boundary (bool, (n_nodes,))."""
        on = np.zeros(len(self.nodes), dtype=bool)
        on[self._edge_nodes[self.dirichlet_edges].ravel()] = True
        return on

    def unknowns(self, iterative: bool) -> tuple[np.ndarray, sp.csr_matrix]:
        """(the edges that carry values in the assembly: every edge off the Dirichlet boundary,
        Q: those edges' values from the unknowns). The unknowns are the true edges off the
        boundary: all of them in edge order for the iterative (ungauged) solver; for a direct
        solver, less a spanning tree of the true nodes (the tree-cotree gauge on the edges
        between true nodes) in nested-dissection order."""
        cache = self.__dict__.setdefault("_unknowns", {})
        if iterative in cache:
            return cache[iterative]
        free = ~self.dirichlet_edges
        true_free = self.true_edges[free[self.true_edges]]
        if not iterative:
            true_free = self._gauged(true_free)
            mid = 2 * self.edge_start[true_free]
            mid[np.arange(len(true_free)), self.edge_axis[true_free]] += \
                self.edge_length[true_free]
            true_free = true_free[nested_dissection_points(mid, aligned=self.depth > 0)]
        column = np.full(self.n_edges, -1, dtype=np.int64)
        column[self.true_edges] = np.arange(self.true_edges.size)
        Q = sp.csr_matrix(self.constraint[np.nonzero(free)[0]][:, column[true_free]])
        cache[iterative] = (free, Q)
        return cache[iterative]

    def _gauged(self, true_free: np.ndarray) -> np.ndarray:
        """``true_free`` less a spanning tree of its edges between true nodes, with every
        boundary node merged into the root."""
        is_true = np.zeros(len(self.nodes), dtype=bool)
        is_true[self.true_nodes] = True
        en = self._edge_nodes[true_free]
        graph = true_free[np.all(is_true[en], axis=1)]
        compact = np.full(len(self.nodes), -1, dtype=np.int64)
        compact[self.true_nodes] = np.arange(self.true_nodes.size)
        boundary = np.nonzero(self.boundary_nodes()[self.true_nodes])[0]
        # the boundary nodes marked by loops on the Dirichlet side (never tree edges)
        edge_nodes = np.concatenate([compact[self._edge_nodes[graph]],
                                     np.stack([boundary, boundary], axis=1)])
        dirichlet = np.concatenate([np.zeros(graph.size, bool), np.ones(boundary.size, bool)])
        tree = tree_edges(edge_nodes, dirichlet, self.true_nodes.size)[:graph.size]
        if int(tree.sum()) != self.true_nodes.size - boundary.size:
            raise ModelError("refined mesh: the edges between true nodes do not span them (no "
                             "tree-cotree gauge); use the iterative solver (solver: backend: "
                             "iterative)")
        drop = np.zeros(self.n_edges, dtype=bool)
        drop[graph[tree]] = True
        return true_free[~drop[true_free]]

    def auxiliary_restriction(self) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """For the auxiliary-space preconditioner: (the unknowns of the iterative solver as
        rows of the free edges: a selection, the interior nodes' values from the interior
        true nodes: the trilinear constraints)."""
        free = ~self.dirichlet_edges
        free_ids = np.nonzero(free)[0]
        true_free = self.true_edges[free[self.true_edges]]
        rows = sp.csr_matrix((np.ones(true_free.size),
                              (np.arange(true_free.size), np.searchsorted(free_ids, true_free))),
                             shape=(true_free.size, free_ids.size))
        interior = ~self.boundary_nodes()
        true_interior = interior[self.true_nodes]
        nodal = sp.csr_matrix(self.node_constraint[np.nonzero(interior)[0]][:, true_interior])
        return rows, nodal

    # --- values on the leaves ------------------------------------------------------------
    def from_base_nodes(self, values: np.ndarray) -> np.ndarray:
        """Trilinear interpolation of values at the base mesh's nodes to this mesh's nodes
        (exact for functions trilinear in each base cell, e.g. the motion weights)."""
        n = 2 ** self.depth
        shape = np.array(self.base.shape)
        cell = np.minimum(self.node_index // n, shape - 1)
        t = (self.node_index - cell * n) / n
        out = np.zeros(len(self.nodes))
        for a, b, c in _CORNERS:
            w = _lin(t[:, 0], a) * _lin(t[:, 1], b) * _lin(t[:, 2], c)
            out += w * values[self.base.node_id(cell[:, 0] + a, cell[:, 1] + b, cell[:, 2] + c)]
        return out

    def leaves_of_base(self, base_cells: np.ndarray) -> np.ndarray:
        """The leaf of each structured cell in ``base_cells`` that is not refined (-1 where it
        is)."""
        cache = self.__dict__.get("_leaf_of_base")
        if cache is None:
            cache = np.full(self.base.n_cells, -1, dtype=np.int64)
            whole = np.nonzero(self.level == 0)[0]
            cache[self.base_cell[whole]] = whole
            self._leaf_of_base = cache
        return cache[base_cells]


def refine_mesh(base: HexMesh, regions: Sequence[RefineRegion],
                check_cells: Callable[[int], None] | None = None) -> RefinedMesh:
    """``base`` with the cells overlapping each region split ``levels`` times, then 2:1
    balanced (see the module docstring). No region: the base mesh as a RefinedMesh.
    ``check_cells``: called with the number of leaves once it is known, before they are
    built (e.g. to refuse a mesh that would not fit in memory)."""
    depth = max((r.levels for r in regions), default=0)
    n = 2 ** depth
    nx, ny, nz = base.shape
    fine = [subdivide_axis(c, n) for c in base.coords]
    target = np.zeros((nx * n, ny * n, nz * n), dtype=np.int8)
    for r in regions:
        m = [(fine[a][1:] > r.lo[a] + _TOL_M) & (fine[a][:-1] < r.hi[a] - _TOL_M)
             for a in range(3)]
        inside = m[0][:, None, None] & m[1][None, :, None] & m[2][None, None, :]
        target[inside] = np.maximum(target[inside], r.levels)
    level = np.zeros(target.shape, dtype=np.int8)
    while depth:  # 2:1 balance between bricks that touch
        level = _leaf_levels(target, depth)
        need = maximum_filter(level, size=3, mode="nearest") - 1
        if np.all(level >= need):
            break
        target = np.maximum(target, need).astype(np.int8)
    if check_cells is not None:  # a leaf of level l covers 8^(depth - l) fine cells
        check_cells(int(round(float(np.sum(np.power(8.0, level - depth))))))
    i, j, k = base.cell_ijk()
    current = np.stack([i, j, k], axis=1).astype(np.int64) * n
    current_base = np.arange(base.n_cells)
    origins, levels, base_cells = [], [], []
    for lv in range(depth + 1):
        size = 2 ** (depth - lv)
        if lv < depth:
            block = _blocks(target, size).max(axis=(1, 3, 5))
            b = current // size
            split = block[b[:, 0], b[:, 1], b[:, 2]] > lv
        else:
            split = np.zeros(len(current), dtype=bool)
        origins.append(current[~split])
        levels.append(np.full(int((~split).sum()), lv, dtype=np.int64))
        base_cells.append(current_base[~split])
        half = size // 2
        current = (current[split][:, None, :] + half * _CORNERS[None]).reshape(-1, 3)
        current_base = np.repeat(current_base[split], 8)
    return RefinedMesh(base, depth, np.concatenate(origins), np.concatenate(levels),
                       np.concatenate(base_cells))


def node_weights(mesh: Any, geometry: Any, body: Any) -> np.ndarray:
    """The motion weights of ``body`` (:func:`motion.body_weights`) at ``mesh``'s nodes; on a
    refined mesh interpolated from its base mesh (the weights are trilinear in each base
    cell: exact)."""
    from .motion import body_weights

    if isinstance(mesh, RefinedMesh):
        return mesh.from_base_nodes(body_weights(mesh.base, geometry, body))
    return body_weights(mesh, geometry, body)
