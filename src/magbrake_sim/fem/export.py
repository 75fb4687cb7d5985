"""Field export: legacy VTK unstructured grid (ParaView reads it; no extra dependency) and
PNG pictures of |B| with field lines on a section (like the paper's Fig. 18) and of the mesh.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .geometry import AXES
from .problem import Solution

__all__ = ["write_vtk", "write_png", "write_mesh_png", "cell_fields"]

_VTK_HEXAHEDRON = 12
# VTK's hexahedron corner order from the mesh's local (a, b, c) -> a + 2b + 4c order
_VTK_ORDER = [0, 1, 3, 2, 4, 5, 7, 6]


def cell_fields(sol: Solution) -> dict[str, np.ndarray]:
    """Cell averages of B [T] and H [A/m], |B| and the material index."""
    B = sol.B.mean(axis=1)
    H = sol.H.mean(axis=1)
    return {"B_T": B, "H_A_per_m": H, "B_magnitude_T": np.linalg.norm(B, axis=1),
            "material": sol.problem.mesh.cell_material.astype(float)}


def write_vtk(sol: Solution, path: Path) -> Path:
    """The modelled part (half/quarter for symmetry) as a legacy ASCII .vtk file."""
    path = Path(path)
    if path.suffix not in (".vtk",):
        path = path.with_suffix(".vtk")
    mesh = sol.problem.mesh
    cells = mesh.cell_nodes()[:, _VTK_ORDER]
    fields = cell_fields(sol)
    with path.open("w") as f:
        f.write("# vtk DataFile Version 3.0\nmagbrake fem fields\nASCII\n"
                "DATASET UNSTRUCTURED_GRID\n")
        f.write(f"POINTS {len(mesh.nodes)} double\n")
        np.savetxt(f, mesh.nodes, fmt="%.9g")
        f.write(f"CELLS {len(cells)} {len(cells) * 9}\n")
        np.savetxt(f, np.column_stack([np.full(len(cells), 8), cells]), fmt="%d")
        f.write(f"CELL_TYPES {len(cells)}\n")
        np.savetxt(f, np.full(len(cells), _VTK_HEXAHEDRON), fmt="%d")
        f.write(f"CELL_DATA {len(cells)}\n")
        for name, v in fields.items():
            if v.ndim == 2:
                f.write(f"VECTORS {name} double\n")
                np.savetxt(f, v, fmt="%.9g")
            else:
                f.write(f"SCALARS {name} double 1\nLOOKUP_TABLE default\n")
                np.savetxt(f, v, fmt="%.9g")
    return path


def _section(sol: Solution, axis: int, value: float):
    """Cell-centre grid and cell-average B on the layer of cells containing axis = value,
    mirrored over the symmetry planes in the section."""
    mesh = sol.problem.reference_mesh
    coords = mesh.coords
    idx = int(np.clip(np.searchsorted(coords[axis], value) - 1, 0, len(coords[axis]) - 2))
    nx, ny, nz = mesh.shape
    B = sol.B.mean(axis=1).reshape(nz, ny, nx, 3)  # cells numbered i fastest
    Bc = np.moveaxis(B, [2, 1, 0], [0, 1, 2])  # (nx, ny, nz, 3)
    Bs = np.take(Bc, idx, axis=axis)
    a, b = [k for k in range(3) if k != axis]
    ca, cb = (0.5 * (coords[k][1:] + coords[k][:-1]) for k in (a, b))
    ea, eb = coords[a], coords[b]
    for s in mesh.symmetry:
        if s.axis not in (a, b):
            continue
        sign = np.where(np.arange(3) == s.axis, 1.0, -1.0)
        if s.kind == "flux_tangent":
            sign = -sign
        ax = 0 if s.axis == a else 1
        mirrored = np.flip(Bs, axis=ax) * sign
        Bs = np.concatenate([mirrored, Bs], axis=ax)
        if ax == 0:
            ca = np.concatenate([2 * s.value - ca[::-1], ca])
            ea = np.concatenate([2 * s.value - ea[::-1][:-1], ea])
        else:
            cb = np.concatenate([2 * s.value - cb[::-1], cb])
            eb = np.concatenate([2 * s.value - eb[::-1][:-1], eb])
    return a, b, ca, cb, ea, eb, Bs


def _outline(ax_plot, geometry, axis: int, value: float, a: int, b: int) -> None:
    from matplotlib.patches import Rectangle
    for box in geometry.boxes:
        if box.lo[axis] <= value <= box.hi[axis]:
            ax_plot.add_patch(Rectangle((box.lo[b], box.lo[a]), box.hi[b] - box.lo[b],
                                        box.hi[a] - box.lo[a], fill=False, lw=0.8,
                                        ec="white"))
    for coil in geometry.coils:
        for lo, hi in coil.side_boxes():
            if lo[axis] <= value <= hi[axis]:
                ax_plot.add_patch(Rectangle((lo[b], lo[a]), hi[b] - lo[b], hi[a] - lo[a],
                                            fill=False, lw=0.8, ec="orange", ls="--"))


def write_png(sol: Solution, path: Path, axis: int = 0, value: float = 0.0,
              window_m: float = 0.09) -> Path:
    """|B| and field lines on the section axis = value (default x = 0, across the rail)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.interpolate import RegularGridInterpolator

    a, b, ca, cb, ea, eb, Bs = _section(sol, axis, value)
    mag = np.linalg.norm(Bs, axis=2)
    fig, ax = plt.subplots(figsize=(7, 6))
    pc = ax.pcolormesh(eb, ea, mag, shading="flat", cmap="inferno")
    fig.colorbar(pc, ax=ax, label="|B| [T]")
    centre = sol.problem.geometry.reference_point(sol.problem.geometry.bodies[0])
    lb = np.linspace(max(cb[0], centre[b] - window_m), min(cb[-1], centre[b] + window_m), 160)
    la = np.linspace(max(ca[0], centre[a] - window_m), min(ca[-1], centre[a] + window_m), 160)
    comp = [RegularGridInterpolator((ca, cb), Bs[..., k]) for k in (a, b)]
    A, Bg = np.meshgrid(la, lb, indexing="ij")
    pts = np.stack([A.ravel(), Bg.ravel()], axis=1)
    Ua = comp[0](pts).reshape(A.shape)
    Ub = comp[1](pts).reshape(A.shape)
    ax.streamplot(lb, la, Ub, Ua, color="cyan", density=1.4, linewidth=0.6, arrowsize=0.6)
    _outline(ax, sol.problem.geometry, axis, value, a, b)
    ax.set_xlim(lb[0], lb[-1])
    ax.set_ylim(la[0], la[-1])
    ax.set_aspect("equal")
    ax.set_xlabel(f"{AXES[b]} [m]")
    ax.set_ylabel(f"{AXES[a]} [m]")
    currents = ", ".join(f"{n} {i:g} A" for n, i in sol.currents_A.items())
    ax.set_title(f"{sol.problem.geometry.name}: |B| and field lines at {AXES[axis]} = "
                 f"{value:g} m ({currents})", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def write_mesh_png(problem, path: Path, window_m: float = 0.12) -> Path:
    """Geometry and mesh lines on the sections x = 0 (across the rail) and z = pole centre."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mesh, geo = problem.reference_mesh, problem.geometry
    pole = next((bx for bx in geo.boxes if bx.lo[2] > 0), geo.boxes[0])
    zc = 0.5 * (pole.lo[2] + pole.hi[2])
    fig, axes = plt.subplots(1, 2, figsize=(12, 6))
    for ax, (axis, value) in zip(axes, ((0, 0.0), (2, zc)), strict=True):
        a, b = (1, 2) if axis == 0 else (1, 0)
        for c in mesh.coords[b]:
            ax.axvline(c, color="0.75", lw=0.3)
        for c in mesh.coords[a]:
            ax.axhline(c, color="0.75", lw=0.3)
        from matplotlib.patches import Rectangle
        for box in geo.boxes:
            if box.lo[axis] <= value <= box.hi[axis]:
                ax.add_patch(Rectangle((box.lo[b], box.lo[a]), box.hi[b] - box.lo[b],
                                       box.hi[a] - box.lo[a], alpha=0.4,
                                       fc="steelblue" if "rail" in box.material else "grey"))
        for coil in geo.coils:
            for lo, hi in coil.side_boxes():
                if lo[axis] <= value <= hi[axis]:
                    ax.add_patch(Rectangle((lo[b], lo[a]), hi[b] - lo[b], hi[a] - lo[a],
                                           alpha=0.6, fc="orange"))
        ax.set_xlim(-window_m, window_m)
        ax.set_ylim(-window_m, window_m)
        ax.set_aspect("equal")
        ax.set_xlabel(f"{AXES[b]} [m]")
        ax.set_ylabel(f"{AXES[a]} [m]")
        ax.set_title(f"section {AXES[axis]} = {value:.4g} m (modelled part and mesh lines)",
                     fontsize=9)
    fig.suptitle(f"{geo.name}: {mesh.n_cells} cells ({'x'.join(map(str, mesh.shape))}), "
                 f"{problem.dofs} DOFs, symmetry "
                 f"{[AXES[s.axis] + '=0 ' + str(s.kind) for s in mesh.symmetry]}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
