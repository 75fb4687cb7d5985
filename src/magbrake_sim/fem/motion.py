"""Moving a body by deforming the mesh around it (same topology, so solutions warm-start and
co-energy differences for virtual work are smooth).

Nodes inside the body's enclosure move rigidly; the weight falls linearly to zero, axis by axis,
from each enclosure face to the nearest face of another magnetic box or coil (or the far
boundary). Every node of another magnetic part must end up with weight zero, else the motion
is refused (remesh instead). A coil's winding is such a part unless the coil moves with the
body; its hole is air and may deform (the coil keeps its source: ``MagnetostaticProblem.moved``).
The same weights are the ramp of the weighted-volume force (``post.volume_force``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import ModelError
from .geometry import Body, Geometry
from .mesh import HexMesh

if TYPE_CHECKING:
    from .refine import RefinedMesh

__all__ = ["rotation_matrix", "body_weights", "moved_nodes", "check_pose_symmetry"]

_TOL_M = 1e-9


def rotation_matrix(alpha_rad: float, beta_rad: float, gamma_rad: float) -> np.ndarray:
    """R = Rz(γ) Ry(β) Rx(α): α about x (roll), β about y (yaw), γ about z (pitch)."""
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    cb, sb = np.cos(beta_rad), np.sin(beta_rad)
    cg, sg = np.cos(gamma_rad), np.sin(gamma_rad)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cg, -sg, 0], [sg, cg, 0], [0, 0, 1]])
    return rz @ ry @ rx


def check_pose_symmetry(mesh: "HexMesh | RefinedMesh", pose: np.ndarray) -> None:
    """A pose must map each symmetry plane onto itself: no translation along its normal and
    rotation only about the normal."""
    for s in mesh.symmetry:
        bad = [k for k in range(3) if k == s.axis and abs(pose[k]) > 0]
        bad += [3 + k for k in range(3) if k != s.axis and abs(pose[3 + k]) > 0]
        if bad:
            names = ("x", "y", "z", "alpha", "beta", "gamma")
            raise ModelError(f"pose components {[names[k] for k in bad]} break the symmetry "
                             f"plane {'xyz'[s.axis]}={s.value}; use a model without it")


def _axis_weight(c: np.ndarray, lo: float, hi: float, stop_lo: float | None,
                 stop_hi: float) -> np.ndarray:
    w = np.zeros_like(c)
    w[(c >= lo - _TOL_M) & (c <= hi + _TOL_M)] = 1.0
    if stop_lo is None:
        w[c < lo] = 1.0  # the enclosure reaches a symmetry plane: nothing below to ramp to
    else:
        m = (c < lo) & (c > stop_lo)
        w[m] = (c[m] - stop_lo) / (lo - stop_lo)
    m = (c > hi) & (c < stop_hi)
    w[m] = (stop_hi - c[m]) / (stop_hi - hi)
    return w


def body_weights(mesh: HexMesh, geometry: Geometry, body: Body) -> np.ndarray:
    """Weight in [0, 1] of each node (n_nodes,): 1 moves with the body, 0 stays."""
    elo, ehi = geometry.enclosure(body)
    faces: list[list[float]] = [[], [], []]
    for b in geometry.boxes:
        if b.name not in body.boxes and geometry.materials[b.material].is_magnetic:
            for a in range(3):
                faces[a] += [b.lo[a], b.hi[a]]
    for c in geometry.coils:
        if c.body != body.name:
            for a, f in enumerate(c.faces()):
                faces[a] += f
    weights = []
    for a in range(3):
        coords = mesh.coords[a]
        planes = np.asarray(faces[a] + [coords[0], coords[-1]])
        below = planes[planes < elo[a] - _TOL_M]
        above = planes[planes > ehi[a] + _TOL_M]
        stop_lo = float(below.max()) if below.size else None
        if stop_lo is None and not any(s.axis == a for s in mesh.symmetry):
            raise ModelError(f"body {body.name}: enclosure touches the far boundary")
        weights.append(_axis_weight(coords, elo[a], ehi[a], stop_lo, float(above.min())))
    W = weights[0][:, None, None] * weights[1][None, :, None] * weights[2][None, None, :]
    w = W.ravel("F")
    # other magnetic cells must stay where they are
    mags = np.nonzero([geometry.materials[m].is_magnetic for m in mesh.materials])[0]
    other = np.isin(mesh.cell_material, mags)
    cell_nodes = mesh.cell_nodes()
    centres = mesh.nodes[cell_nodes].mean(axis=1)
    inside = np.all((centres > elo) & (centres < ehi), axis=1)
    if np.any(w[cell_nodes[other & ~inside]] > 0):
        raise ModelError(f"body {body.name}: moving it by mesh deformation would drag another "
                         f"magnetic part; remesh instead")
    return w


def moved_nodes(mesh: "HexMesh | RefinedMesh", weights: np.ndarray, pose: np.ndarray,
                centre_m: np.ndarray) -> np.ndarray:
    """Nodes after the body's small rigid motion pose = (dx, dy, dz, α, β, γ) about centre."""
    pose = np.asarray(pose, dtype=float)
    check_pose_symmetry(mesh, pose)
    R = rotation_matrix(*pose[3:])
    p = mesh.nodes
    rigid = (p - centre_m) @ R.T + centre_m + pose[:3]
    return p + weights[:, None] * (rigid - p)
