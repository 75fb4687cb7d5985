"""Forces and moments: Maxwell stress tensor on each body's enclosure (a closed box of mesh
faces in air), and virtual work (central difference of the co-energy at constant current with
the body moved by mesh deformation) as an independent check.

In air T = (B Bᵀ - ½ |B|² I) / μ0; the traction on the enclosure with outward normal n is T n.
B on a face is the average of the two cells that share it (exact for the normal component,
second-order for the tangential one). Symmetry planes: the traction points are mirrored.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..materials import MU0
from .element import gauss_points, jacobians, map_points, physical_curls
from .problem import MagnetostaticProblem, Solution

__all__ = ["BodyForce", "maxwell_force", "maxwell_force_and_derivative", "virtual_work_force", "body_forces"]

_TANGENTS = {0: (1, 2), 1: (2, 0), 2: (0, 1)}  # (t1, t2) with t1 × t2 = +axis


@dataclass
class BodyForce:
    force_N: np.ndarray  # (3,)
    moment_Nm: np.ndarray  # (3,) about the body's reference point (moved with it)


def _face_samples(sol: Solution, axis: int, index: int, ranges, outward: float,
                  edges: list[np.ndarray]):
    """Points, B and n dA at 2x2 Gauss points of the faces of plane ``index`` along ``axis``
    (one B = curl for each edge-value vector in ``edges``)."""
    mesh = sol.problem.mesh
    t1, t2 = _TANGENTS[axis]
    g2, w2 = gauss_points(2)
    Bs, pts, nda = [[] for _ in edges], None, None
    for side, xi in ((index - 1, 1.0), (index, 0.0)):
        ijk = [None, None, None]
        ijk[axis] = np.array([side])
        ijk[t1], ijk[t2] = ranges[t1], ranges[t2]
        I, J, K = np.meshgrid(*ijk, indexing="ij")
        nx, ny, _ = mesh.shape
        cells = (I + nx * (J + ny * K)).ravel()
        ref = np.zeros((len(g2), 3))
        ref[:, axis] = xi
        ref[:, t1], ref[:, t2] = g2[:, 0], g2[:, 1]
        corners = mesh.nodes[mesh.cell_nodes()[cells]]
        curls, _ = physical_curls(corners, ref)
        cell_edges = mesh.cell_edges()[cells]
        for k, e in enumerate(edges):
            Bs[k].append(np.einsum("eqai,ea->eqi", curls, e[cell_edges]))
        if pts is None:
            pts = map_points(corners, ref)
            Jm = jacobians(corners, ref)
            nda = outward * np.cross(Jm[..., t1], Jm[..., t2]) * w2[None, :, None]
    return (pts.reshape(-1, 3), [(0.5 * (b[0] + b[1])).reshape(-1, 3) for b in Bs],
            nda.reshape(-1, 3))


def _mirror(points, vectors, symmetry):
    """Add the mirror images of (points, polar vectors) for each symmetry plane."""
    for s in symmetry:
        p2, v2 = points.copy(), vectors.copy()
        p2[:, s.axis] = 2 * s.value - p2[:, s.axis]
        v2[:, s.axis] = -v2[:, s.axis]
        points, vectors = np.concatenate([points, p2]), np.concatenate([vectors, v2])
    return points, vectors


def maxwell_force(sol: Solution, body_name: str,
                  d_edges: np.ndarray | None = None) -> BodyForce:
    """Force [N] and moment [N m] on a body from the stress tensor on its enclosure.

    With ``d_edges`` (a field increment δA, e.g. ∂A/∂i), the linearised stress gives the
    derivative of force and moment along it (for reciprocity: ∂F/∂i = ∂ψ/∂x)."""
    force, derivative = maxwell_force_and_derivative(sol, body_name, d_edges)
    return force if d_edges is None else derivative


def maxwell_force_and_derivative(sol: Solution, body_name: str,
                                 d_edges: np.ndarray | None = None
                                 ) -> tuple[BodyForce, BodyForce | None]:
    """The stress-tensor force and moment, and (with ``d_edges``) their derivative along δA,
    from one pass over the enclosure's faces (the same numbers as two maxwell_force calls)."""
    prob = sol.problem
    geo, mesh = prob.geometry, prob.reference_mesh
    body = prob.body(body_name)
    elo, ehi = geo.enclosure(body)
    edges = [sol.edge_values()]
    if d_edges is not None:
        edges.append(prob._full(d_edges))
    on_plane = {s.axis for s in mesh.symmetry}
    # on a symmetry axis the enclosure's lower half is the mirror image: start at the plane
    lo_idx = [0 if a in on_plane and elo[a] <= mesh.coords[a][0] else
              mesh.plane_index(a, elo[a]) for a in range(3)]
    hi_idx = [mesh.plane_index(a, ehi[a]) for a in range(3)]
    ranges = [np.arange(lo_idx[a], hi_idx[a]) for a in range(3)]
    P, T, dT = [], [], []
    for a in range(3):
        for idx, outward in ((lo_idx[a], -1.0), (hi_idx[a], 1.0)):
            if idx == 0 and a in on_plane:
                continue  # a symmetry plane is not part of the closed surface
            pts, Bs, nda = _face_samples(sol, a, idx, ranges, outward, edges)
            B = Bs[0]
            bn = np.einsum("ni,ni->n", B, nda)
            T.append((B * bn[:, None]
                      - 0.5 * np.einsum("ni,ni->n", B, B)[:, None] * nda) / MU0)
            if d_edges is not None:
                dB = Bs[1]
                dbn = np.einsum("ni,ni->n", dB, nda)
                dT.append((dB * bn[:, None] + B * dbn[:, None]
                           - np.einsum("ni,ni->n", B, dB)[:, None] * nda) / MU0)
            P.append(pts)
    ref = geo.reference_point(body) + prob.pose.get(body_name, np.zeros(6))[:3]
    out = []
    for tr in (T, dT) if d_edges is not None else (T,):
        pts, t = _mirror(np.concatenate(P), np.concatenate(tr), mesh.symmetry)
        out.append(BodyForce(t.sum(axis=0), np.cross(pts - ref, t).sum(axis=0)))
    return out[0], (out[1] if d_edges is not None else None)


def body_forces(sol: Solution) -> dict[str, BodyForce]:
    return {b.name: maxwell_force(sol, b.name) for b in sol.problem.geometry.bodies}


def virtual_work_force(problem: MagnetostaticProblem, base: Solution, body_name: str,
                       component: int, delta: float, base_pose=None) -> float:
    """∂W'/∂x_component at constant current by central difference (±delta, m or rad) of the
    co-energy with the body moved by mesh deformation (same mesh topology) from
    ``base_pose`` (default: the reference mesh's pose)."""
    values = []
    for sign in (1.0, -1.0):
        pose = np.zeros(6) if base_pose is None else np.array(base_pose, float)
        pose[component] += sign * delta
        moved = problem.moved(body_name, pose)
        sol = moved.solve(base.currents_A, a0=base.a, rtol=1e-10)
        values.append(sol.coenergy_J())
    return (values[0] - values[1]) / (2.0 * delta)
