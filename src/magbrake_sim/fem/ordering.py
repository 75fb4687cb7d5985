"""Geometric nested-dissection ordering of the edge DOFs of a structured mesh.

A fill-reducing ordering for direct solvers that have no good one of their own (scipy's
SuperLU): split the index box of cells along its longest side, number both halves
recursively, the separating plane's edges last. On a structured grid this is the classic
George nested dissection, with O(n^(4/3)) fill in 3D instead of the O(n^(5/3)) of banded
orderings.
"""
from __future__ import annotations

import numpy as np

__all__ = ["nested_dissection", "nested_dissection_points"]

_LEAF_EDGES = 96  # stop splitting below this many edges


def _doubled_coords(shape) -> np.ndarray:
    """Edge midpoints in doubled node-index coordinates (n_edges, 3), edges in mesh order."""
    nx, ny, nz = shape
    parts = []
    for d, (mx, my, mz) in enumerate(((nx, ny + 1, nz + 1), (nx + 1, ny, nz + 1),
                                      (nx + 1, ny + 1, nz))):
        k, j, i = np.meshgrid(np.arange(mz), np.arange(my), np.arange(mx), indexing="ij")
        c = np.stack([2 * i.ravel(), 2 * j.ravel(), 2 * k.ravel()], axis=1)
        c[:, d] += 1
        parts.append(c)
    return np.concatenate(parts)


def _aligned_plane(lo: int, hi: int, middle: int) -> int:
    """The multiple of the largest power of two (at least 2) within the middle half of
    [lo, hi], else ``middle``."""
    quarter = (hi - lo) / 4.0
    step = 2 ** max(1, int(np.log2(max(hi - lo, 2))))
    while step >= 2:
        plane = int(round(middle / step)) * step
        if lo + quarter <= plane <= hi - quarter:
            return plane
        step //= 2
    return middle


def nested_dissection(shape, edges: np.ndarray) -> np.ndarray:
    """Permutation of ``edges`` (global edge ids, e.g. the free ones): positions in order."""
    return nested_dissection_points(_doubled_coords(shape)[edges])


def nested_dissection_points(coords: np.ndarray, aligned: bool = False) -> np.ndarray:
    """Permutation of edges given by their midpoints in doubled node-index coordinates
    (m, 3) integers (node planes even): positions in order. ``aligned``: split at the
    multiple of the largest power of two in the middle half of the box instead of at its
    middle (a locally refined mesh in its finest index space: such planes cut no brick, so
    they separate)."""
    out: list[np.ndarray] = []
    stack = [(np.arange(len(coords)), coords.min(axis=0), coords.max(axis=0), False)]
    while stack:
        idx, lo, hi, emit = stack.pop()
        if emit:
            out.append(idx)
            continue
        if idx.size <= _LEAF_EDGES:
            out.append(idx)
            continue
        a = int(np.argmax(hi - lo))
        mid = (lo[a] + hi[a]) // 2
        mid += mid % 2  # a node plane has an even doubled coordinate
        if aligned:
            mid = _aligned_plane(int(lo[a]), int(hi[a]), int(mid))
        if mid <= lo[a] or mid >= hi[a]:
            out.append(idx)
            continue
        c = coords[idx, a]
        left, sep, right = idx[c < mid], idx[c == mid], idx[c > mid]
        lhi, rlo = hi.copy(), lo.copy()
        lhi[a], rlo[a] = mid - 1, mid + 1
        # LIFO: push the separator first so it is emitted after both halves
        stack.append((sep, lo, hi, True))
        stack.append((right, rlo, hi, False))
        stack.append((left, lo, lhi, False))
    return np.concatenate(out)
