"""Tree-cotree gauge for the edge-element vector potential.

The curl-curl operator is singular on discrete gradients. Fixing A = 0 on the edges of a
spanning tree of the mesh graph (with every node on a Dirichlet boundary merged into one root)
removes exactly that null space: the remaining (cotree) system is symmetric positive definite,
and B = curl A is unchanged because the source term ∫ i τ · curl N is orthogonal to gradients
by construction. A breadth-first tree keeps the tree paths short, which keeps the conditioning
of the gauged system acceptable for a direct solver.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order

__all__ = ["tree_edges", "free_dofs"]


def tree_edges(edge_nodes: np.ndarray, dirichlet: np.ndarray, n_nodes: int) -> np.ndarray:
    """Boolean mask of the spanning-tree edges among the non-Dirichlet edges."""
    on_boundary = np.zeros(n_nodes + 1, dtype=bool)
    on_boundary[edge_nodes[dirichlet].ravel()] = True
    root = n_nodes
    node_map = np.where(on_boundary[:n_nodes], root, np.arange(n_nodes))
    if not on_boundary.any():
        root = 0
        node_map = np.arange(n_nodes)
    cand = np.nonzero(~dirichlet)[0]
    u = node_map[edge_nodes[cand, 0]]
    v = node_map[edge_nodes[cand, 1]]
    ok = u != v  # an edge between two root nodes would be a loop
    cand, u, v = cand[ok], u[ok], v[ok]
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    key = lo.astype(np.int64) * (n_nodes + 1) + hi
    _, first = np.unique(key, return_index=True)  # one edge per node pair
    cand, lo, hi, key = cand[first], lo[first], hi[first], key[first]
    n = n_nodes + 1
    graph = sp.coo_matrix((np.ones(len(cand)), (lo, hi)), shape=(n, n)).tocsr()
    _, pred = breadth_first_order(graph, root, directed=False, return_predecessors=True)
    child = np.nonzero(pred >= 0)[0]
    a, b = np.minimum(child, pred[child]), np.maximum(child, pred[child])
    pos = np.searchsorted(key, a.astype(np.int64) * (n_nodes + 1) + b)
    mask = np.zeros(len(dirichlet), dtype=bool)
    mask[cand[pos]] = True
    return mask


def free_dofs(edge_nodes: np.ndarray, dirichlet: np.ndarray, n_nodes: int) -> np.ndarray:
    """Edges whose values are unknowns: neither on a Dirichlet boundary nor in the tree."""
    return ~dirichlet & ~tree_edges(edge_nodes, dirichlet, n_nodes)
