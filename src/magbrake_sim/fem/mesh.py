"""Structured, graded hexahedral mesh that follows every box and coil face.

The mesh is a tensor product of three graded 1-D grids. Element sizes grow geometrically away
from the faces of magnetic boxes and coils (``h = min(h_max, h_min + (g - 1) d)`` with d the
distance to the nearest face, so neighbouring cells differ by about the growth rate g). Nodes
may later be moved (pose changes) without changing the topology, so elements are general
trilinear hexahedra.

Numbering: nodes (i, j, k) -> i + (nx+1) (j + (ny+1) k); x-edges first, then y- and z-edges,
each oriented towards increasing index; cells (i, j, k) -> i + nx (j + ny k).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .geometry import AXES, Geometry, SymmetryPlane

__all__ = ["MeshControls", "RefineRegion", "HexMesh", "grade_axis", "build_mesh",
           "estimate_memory_bytes"]

_SAMPLES_PER_INTERVAL = 400  # resolution of the numerical ∫ ds / h(s) when placing nodes
_FACE_TOL_M = 1e-9  # coordinates closer than this are one mesh plane
# estimate_memory_bytes (fitted to measured peaks, benchmarks/results_fem.md section 9): gauged
# unknowns per cell; the interpreter and libraries; per cell, the direct path's fields and
# matrices and the whole iterative solve; the constant of the direct factor's n^(4/3)
_DOFS_PER_CELL = 2.0
_BASE_BYTES = 300e6
_DIRECT_BYTES_PER_CELL = 7000.0
_ITERATIVE_BYTES_PER_CELL = 13500.0
_DIRECT_FACTOR_BYTES = 520.0
MAX_REFINE_LEVELS = 4  # a region splits its cells into at most (2^4)^3


@dataclass(frozen=True)
class RefineRegion:
    """A box [m] whose cells are split into 8, ``levels`` times (local refinement,
    :mod:`refine`)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    levels: int = 1

    def __post_init__(self) -> None:
        if not all(a < b for a, b in zip(self.lo, self.hi, strict=True)):
            raise ConfigError(f"mesh refine: expected lo < hi on every axis, found lo "
                              f"{list(self.lo)}, hi {list(self.hi)}")
        if not 1 <= self.levels <= MAX_REFINE_LEVELS:
            raise ConfigError(f"mesh refine: expected 1 <= levels <= {MAX_REFINE_LEVELS}, "
                              f"found {self.levels}")

    def key(self) -> tuple:
        return (tuple(self.lo), tuple(self.hi), self.levels)


@dataclass(frozen=True)
class MeshControls:
    """Element size controls. Defaults are Table 1's (COMSOL free mesh of the pad only); a
    structured mesh of the surrounding air needs a larger ``max_size_m`` to fit in memory."""

    min_size_m: float = 0.000304
    max_size_m: float = 0.00169
    growth_rate: float = 1.3
    min_cells_per_interval: int = 1
    memory_fraction: float = 0.5  # share of available memory a mesh may plan to use
    # regions refined locally (split cells with hanging-node constraints); none: the
    # structured mesh
    refine: tuple[RefineRegion, ...] = ()

    def __post_init__(self) -> None:
        if not (0 < self.min_size_m <= self.max_size_m):
            raise ConfigError(f"mesh: expected 0 < min_size_m <= max_size_m, found "
                              f"{self.min_size_m}, {self.max_size_m}")
        if not self.growth_rate > 1.0:
            raise ConfigError(f"mesh: expected growth_rate > 1, found {self.growth_rate}")

    def key(self) -> tuple:
        base = (self.min_size_m, self.max_size_m, self.growth_rate, self.min_cells_per_interval)
        return base + (tuple(r.key() for r in self.refine),) if self.refine else base


def _unique_sorted(values, tol: float = _FACE_TOL_M) -> np.ndarray:
    v = np.sort(np.asarray(values, dtype=float))
    keep = np.concatenate([[True], np.diff(v) > tol])
    return v[keep]


def grade_axis(lo: float, hi: float, breaks, refine, controls: MeshControls) -> np.ndarray:
    """Node coordinates on [lo, hi] containing every break, graded from the refine points."""
    pts = _unique_sorted([lo, hi, *[b for b in breaks if lo < b < hi]])
    refine = np.asarray([r for r in refine if lo - 1e-12 <= r <= hi + 1e-12] or [lo], float)
    h_min, h_max, g = controls.min_size_m, controls.max_size_m, controls.growth_rate
    nodes = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        s = np.linspace(a, b, _SAMPLES_PER_INTERVAL + 1)
        d = np.min(np.abs(s[:, None] - refine[None, :]), axis=1)
        h = np.minimum(h_max, h_min + (g - 1.0) * d)
        # cumulative number of cells along the interval (trapezoid rule of 1/h)
        inv = 1.0 / h
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(s))])
        n = max(controls.min_cells_per_interval, int(np.ceil(cum[-1] - 1e-9)))
        targets = np.linspace(0.0, cum[-1], n + 1)[1:-1]
        nodes.extend(np.interp(targets, cum, s))
        nodes.append(b)
    return np.asarray(nodes)


def estimate_memory_bytes(cells: int, backend: Any = "superlu") -> int:
    """Peak memory [B] of a nonlinear solve on a mesh of ``cells`` bricks (fitted to the
    measured peak resident set, benchmarks/results_fem.md).

    Per cell, whatever the solver: curl basis at 8 points, element-matrix positions, B, H and
    tangents at the points, the CSR tangent. The direct factor of ~2 DOFs per cell grows like
    n^(4/3) for 3D nested-dissection orderings; the iterative solver's ungauged matrix,
    Krylov vectors and auxiliary AMG hierarchy grow linearly. ``backend``: a solver backend
    name (``auto`` as it would choose) or an iterative :class:`solver.AuxiliarySpace`.
    """
    from .solver import AUTO_ITERATIVE_MIN_DOFS, AuxiliarySpace

    dofs = _DOFS_PER_CELL * cells
    if backend == "auto":
        backend = "iterative" if dofs >= AUTO_ITERATIVE_MIN_DOFS else "superlu"
    if backend == "iterative" or isinstance(backend, AuxiliarySpace):
        return int(_BASE_BYTES + _ITERATIVE_BYTES_PER_CELL * cells)
    return int(_BASE_BYTES + _DIRECT_BYTES_PER_CELL * cells
               + _DIRECT_FACTOR_BYTES * dofs ** (4.0 / 3.0))


def available_memory_bytes() -> int:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 8 * 1024 ** 3


@dataclass
class HexMesh:
    coords: tuple[np.ndarray, np.ndarray, np.ndarray]  # undeformed node coordinates per axis
    cell_material: np.ndarray  # (ne,) index into materials
    materials: list[str]
    dirichlet_edges: np.ndarray  # bool (n_edges,): n × A = 0 there
    symmetry: list[SymmetryPlane] = field(default_factory=list)
    # (n_nodes, 3), possibly deformed; empty: the grid's nodes (filled in by __post_init__)
    nodes: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))

    def __post_init__(self) -> None:
        if self.nodes.size == 0:
            X, Y, Z = np.meshgrid(*self.coords, indexing="ij")
            self.nodes = np.ascontiguousarray(
                np.stack([X.ravel("F"), Y.ravel("F"), Z.ravel("F")], axis=1))

    # --- sizes ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int, int]:
        cx, cy, cz = self.coords
        return len(cx) - 1, len(cy) - 1, len(cz) - 1

    @property
    def n_cells(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def n_edges(self) -> int:
        nx, ny, nz = self.shape
        return nx * (ny + 1) * (nz + 1) + (nx + 1) * ny * (nz + 1) + (nx + 1) * (ny + 1) * nz

    # --- numbering -----------------------------------------------------------------------
    def node_id(self, i, j, k):
        nx, ny, _ = self.shape
        return i + (nx + 1) * (j + (ny + 1) * k)

    def edge_id(self, direction: int, i, j, k):
        nx, ny, nz = self.shape
        n_x = nx * (ny + 1) * (nz + 1)
        n_y = (nx + 1) * ny * (nz + 1)
        if direction == 0:
            return i + nx * (j + (ny + 1) * k)
        if direction == 1:
            return n_x + i + (nx + 1) * (j + ny * k)
        return n_x + n_y + i + (nx + 1) * (j + (ny + 1) * k)

    def cell_ijk(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nx, ny, nz = self.shape
        e = np.arange(self.n_cells)
        return e % nx, (e // nx) % ny, e // (nx * ny)

    def cell_nodes(self) -> np.ndarray:
        """(ne, 8) node ids, local node a + 2 b + 4 c at reference corner (a, b, c); read-only,
        shared by every mesh of the same grid shape."""
        return _cell_nodes(self.shape)

    def cell_edges(self) -> np.ndarray:
        """(ne, 12) edge ids in the local order of :mod:`element`; read-only, shared by every
        mesh of the same grid shape."""
        return _cell_edges(self.shape)

    def edge_nodes(self) -> np.ndarray:
        """(n_edges, 2) node ids of each edge, from lower to higher index."""
        nx, ny, nz = self.shape
        parts = []
        for d, (mx, my, mz) in enumerate(((nx, ny + 1, nz + 1), (nx + 1, ny, nz + 1),
                                          (nx + 1, ny + 1, nz))):
            kk, jj, ii = np.meshgrid(np.arange(mz), np.arange(my), np.arange(mx), indexing="ij")
            i, j, k = ii.ravel(), jj.ravel(), kk.ravel()
            step = np.eye(3, dtype=int)[d]
            parts.append(np.stack([self.node_id(i, j, k),
                                   self.node_id(i + step[0], j + step[1], k + step[2])], axis=1))
        return np.concatenate(parts)

    def plane_index(self, axis: int, value: float) -> int:
        c = self.coords[axis]
        k = int(np.argmin(np.abs(c - value)))
        if abs(c[k] - value) > 1e-7:
            raise ConfigError(f"mesh: no mesh plane at {AXES[axis]} = {value}")
        return k

    def with_nodes(self, nodes: np.ndarray) -> "HexMesh":
        """Same topology, moved nodes."""
        return HexMesh(self.coords, self.cell_material, self.materials, self.dirichlet_edges,
                       self.symmetry, np.ascontiguousarray(nodes, dtype=float))


def _numbering_mesh(shape: tuple[int, int, int]) -> HexMesh:
    """A mesh with only its grid coordinates (zeros): numbering depends on the shape alone."""
    m = HexMesh.__new__(HexMesh)
    nx, ny, nz = shape
    m.coords = (np.zeros(nx + 1), np.zeros(ny + 1), np.zeros(nz + 1))
    return m


@functools.lru_cache(maxsize=8)
def _cell_nodes(shape: tuple[int, int, int]) -> np.ndarray:
    m = _numbering_mesh(shape)
    i, j, k = m.cell_ijk()
    out = np.stack([m.node_id(i + a, j + b, k + c)
                    for c in (0, 1) for b in (0, 1) for a in (0, 1)], axis=1)
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=8)
def _cell_edges(shape: tuple[int, int, int]) -> np.ndarray:
    m = _numbering_mesh(shape)
    i, j, k = m.cell_ijk()
    cols = [m.edge_id(0, i, j + b, k + c) for c in (0, 1) for b in (0, 1)]
    cols += [m.edge_id(1, i + a, j, k + c) for c in (0, 1) for a in (0, 1)]
    cols += [m.edge_id(2, i + a, j + b, k) for b in (0, 1) for a in (0, 1)]
    out = np.stack(cols, axis=1)
    out.setflags(write=False)
    return out


def _dirichlet_edges(shape, coords, symmetry: list[SymmetryPlane], mesh: HexMesh) -> np.ndarray:
    """Edges tangential to the far boundary and to flux_tangent symmetry planes."""
    nx, ny, nz = shape
    mask = np.zeros(mesh.n_edges, dtype=bool)
    natural = {(s.axis, 0) for s in symmetry if s.kind == "flux_normal"}
    for axis in range(3):
        for side, idx in ((0, 0), (1, shape[axis])):
            if side == 0 and (axis, 0) in natural:
                continue
            for d in range(3):
                if d == axis:
                    continue
                ranges = [np.arange(nx + (d != 0)), np.arange(ny + (d != 1)),
                          np.arange(nz + (d != 2))]
                ranges[axis] = np.array([idx])
                ei, ej, ek = np.meshgrid(*ranges, indexing="ij")  # edge indices along x, y, z
                mask[mesh.edge_id(d, ei.ravel(), ej.ravel(), ek.ravel())] = True
    return mask


def subdivide_axis(coords: np.ndarray, m: int) -> np.ndarray:
    """Split every interval into ``m`` equal ones (uniform h-refinement for convergence)."""
    t = np.arange(m) / m
    inner = coords[:-1, None] + t[None, :] * np.diff(coords)[:, None]
    return np.concatenate([inner.ravel(), coords[-1:]])


def _check_memory(geometry: Geometry, controls: MeshControls, cells: int, backend: Any,
                  what: str) -> None:
    """ConfigError if a solve on ``cells`` bricks with ``backend`` would need more than
    ``memory_fraction`` of the available memory (``what``: the mesh, for the message)."""
    need = estimate_memory_bytes(cells, backend)
    available = available_memory_bytes()
    have = available * controls.memory_fraction
    if need > have:
        solver = getattr(backend, "name", backend)
        hint = "" if solver in ("iterative", "auto") else \
            ", use the iterative solver (solver: backend: iterative)"
        raise ConfigError(
            f"mesh of {geometry.name}: {what} would need about "
            f"{need / 2**30:.1f} GiB with the {solver} solver, more than the "
            f"{have / 2**30:.1f} GiB allowed (mesh memory_fraction {controls.memory_fraction}"
            f" of {available / 2**30:.1f} GiB available); raise min_size_m/max_size_m, "
            f"raise memory_fraction{hint} or use symmetry")


def build_mesh(geometry: Geometry, controls: MeshControls, check_memory: bool = True,
               subdivide: int = 1, backend: Any = "superlu") -> Any:
    """Mesh the modelled part of ``geometry`` (the half or quarter for symmetry planes);
    ``subdivide`` splits every cell into subdivide³ (convergence studies). ``check_memory``:
    refuse a mesh whose solve with ``backend`` would need more than ``memory_fraction`` of
    the available memory. With ``controls.refine`` regions, the structured mesh refined
    locally (a :class:`refine.RefinedMesh`), else the structured :class:`HexMesh`."""
    if controls.refine:
        from .refine import refine_mesh

        base = build_mesh(geometry, replace(controls, refine=()), check_memory=False,
                          subdivide=subdivide, backend=backend)
        grid = "x".join(str(n) for n in base.shape)

        def check(cells: int) -> None:
            if check_memory:
                _check_memory(geometry, controls, cells, backend,
                              f"{cells} cells ({grid}, refined locally)")
        return refine_mesh(base, controls.refine, check)
    geometry.validate()
    symmetry = geometry.symmetry_kinds()
    lo = np.array(geometry.domain[0], float)
    hi = np.array(geometry.domain[1], float)
    for s in symmetry:
        lo[s.axis] = s.value  # model the upper half-space
    breaks: list[list[float]] = [[], [], []]
    refine: list[list[float]] = [[], [], []]
    for b in geometry.boxes:
        for a in range(3):
            breaks[a] += [b.lo[a], b.hi[a]]
            if geometry.materials[b.material].is_magnetic:
                refine[a] += [b.lo[a], b.hi[a]]
    for c in geometry.coils:
        for a, f in enumerate(c.faces()):
            breaks[a] += f
            refine[a] += f
    for body in geometry.bodies:
        elo, ehi = geometry.enclosure(body)
        for a in range(3):
            breaks[a] += [elo[a], ehi[a]]
    for a in range(3):
        breaks[a] += list(geometry.refine_faces[a]) + list(geometry.planes[a])
        refine[a] += list(geometry.refine_faces[a])
    for s in geometry.symmetry:
        breaks[s.axis].append(s.value)  # so the full model's mesh contains the half model's
    cx, cy, cz = (grade_axis(lo[a], hi[a], breaks[a], refine[a], controls) for a in range(3))
    if subdivide > 1:
        cx, cy, cz = (subdivide_axis(c, subdivide) for c in (cx, cy, cz))
    coords = (cx, cy, cz)
    cells = int(np.prod([len(c) - 1 for c in coords]))
    if check_memory:
        _check_memory(geometry, controls, cells, backend,
                      f"{cells} cells ({'x'.join(str(len(c) - 1) for c in coords)})")
    names = list(geometry.materials)
    centres = [0.5 * (c[1:] + c[:-1]) for c in coords]
    CX, CY, CZ = np.meshgrid(*centres, indexing="ij")
    pts = np.stack([CX.ravel("F"), CY.ravel("F"), CZ.ravel("F")], axis=1)
    mat = np.full(len(pts), names.index("air"), dtype=np.int32)
    for b in geometry.boxes:
        inside = np.all((pts > np.array(b.lo)) & (pts < np.array(b.hi)), axis=1)
        mat[inside] = names.index(b.material)
    mesh = HexMesh(coords, mat, names, np.zeros(0, bool), symmetry)
    mesh.dirichlet_edges = _dirichlet_edges(mesh.shape, coords, symmetry, mesh)
    return mesh
