"""Forces and moments, by three methods (``FORCE_METHODS``):

- ``mst``: the Maxwell stress tensor on each body's enclosure (a closed box of mesh faces in
  air);
- ``volume``: the weighted-volume Maxwell stress, F = -∫ T ∇g dV over the air around the body,
  with g the body's motion weights (1 in the enclosure, falling linearly to 0 at the nearest
  other part, :func:`motion.body_weights`): an average of the surface integral over the
  nested surfaces g = const, and on one mesh the virtual work of a rigid displacement of the
  body carried by that mesh deformation (Coulomb's method);
- ``virtual-work``: central difference of the co-energy at constant current with the body moved
  by mesh deformation (two nonlinear solves per component).

In air T = (B Bᵀ - ½ |B|² I) / μ0; the traction on the enclosure with outward normal n is T n.
B on a face is the average of the two cells that share it (exact for the normal component,
second-order for the tangential one). Symmetry planes: the traction points are mirrored.
"""
from __future__ import annotations

from dataclasses import dataclass
from dataclasses import field as dataclass_field

import numpy as np

from ..errors import ConfigError
from ..materials import MU0
from .cell_kernels import face_stress
from .element import gauss_points, jacobians, map_points, physical_curls
from .problem import MagnetostaticProblem, Solution
from .refine import RefinedMesh, node_weights

__all__ = ["BodyForce", "FORCE_METHODS", "maxwell_force", "maxwell_force_and_derivative",
           "volume_force", "virtual_work_force", "virtual_work_body_force", "body_forces"]

FORCE_METHODS = ("mst", "volume", "virtual-work")
# virtual work step: this fraction of the smallest cell edge at the enclosure (m), and rad per m
# of the body's largest extent for rotations; small against the cells so the mesh stays valid,
# large enough that the co-energy difference stands well above the solves' tolerance
_VW_STEP_FRACTION = 1e-3
_VW_RTOL = 1e-10  # Newton tolerance of the virtual-work solves

_TANGENTS = {0: (1, 2), 1: (2, 0), 2: (0, 1)}  # (t1, t2) with t1 × t2 = +axis


@dataclass
class BodyForce:
    force_N: np.ndarray  # (3,)
    moment_Nm: np.ndarray  # (3,) about the body's reference point (moved with it)


@dataclass
class _Face:
    """One face plane of an enclosure: the cells on both sides of its faces and, for one
    mesh (moved or not), the curls there, the points and n dA at 2x2 Gauss points."""

    axis: int
    outward: float
    cells: np.ndarray  # (2, nf): the cell below (side 0, ξ = 1) and above (side 1, ξ = 0)
    ref: tuple[np.ndarray, np.ndarray]  # reference points (q, 3) on side 0 and side 1
    # On one mesh, from with_geometry (empty arrays until then):
    curls: np.ndarray = dataclass_field(default_factory=lambda: np.empty(0))  # (2, nf, q, 12, 3)
    edges: np.ndarray = dataclass_field(default_factory=lambda: np.empty(0))  # (2, nf, 12) ids
    points: np.ndarray = dataclass_field(default_factory=lambda: np.empty(0))  # (nf·q, 3)
    nda: np.ndarray = dataclass_field(default_factory=lambda: np.empty(0))  # (nf·q, 3)

    def with_geometry(self, mesh, reuse: "_Face | None" = None,
                      changed: np.ndarray | None = None) -> "_Face":
        """This face's curls, points and n dA on ``mesh``; with ``reuse`` (the same face on
        the reference mesh) and ``changed`` (the cells the motion stretched or rotated) only
        those get new curls and n dA: rigidly translated and fixed cells keep the
        reference's (the Jacobian of a translated cell is the same)."""
        t1, t2 = _TANGENTS[self.axis]
        _, w2 = gauss_points(2)
        cell_nodes = mesh.cell_nodes()
        corners = [mesh.nodes[cell_nodes[self.cells[s]]] for s in (0, 1)]

        def nda_of(c):
            Jm = jacobians(c, self.ref[0])
            return self.outward * np.cross(Jm[..., t1], Jm[..., t2]) * w2[None, :, None]

        nf, nq = self.cells.shape[1], self.ref[0].shape[0]
        if reuse is None or changed is None:
            curls = np.stack([physical_curls(corners[s], self.ref[s])[0] for s in (0, 1)])
            edges = np.stack([mesh.cell_edges()[self.cells[s]] for s in (0, 1)])
            nda = nda_of(corners[0])
        else:
            curls, edges = reuse.curls.copy(), reuse.edges
            nda = reuse.nda.reshape(nf, nq, 3).copy()
            for s, rows in enumerate(reuse.changed_rows(changed)):
                if rows.size:
                    curls[s, rows] = physical_curls(corners[s][rows], self.ref[s])[0]
                    if s == 0:
                        nda[rows] = nda_of(corners[0][rows])
        return _Face(self.axis, self.outward, self.cells, self.ref, curls, edges,
                     map_points(corners[0], self.ref[0]).reshape(-1, 3), nda.reshape(-1, 3))

    def changed_rows(self, changed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows (face cells) on side 0 and side 1 that are among the ``changed`` cells, cached
        per set (a translation of one body always changes the same cells)."""
        cache = self.__dict__.setdefault("_rows_cache", {})
        key = changed.tobytes()
        if key not in cache:
            cache[key] = tuple(np.nonzero(np.isin(self.cells[s], changed))[0] for s in (0, 1))
        return cache[key]

    def field(self, e: np.ndarray) -> np.ndarray:
        """B on the face points (nf·q, 3): the average of the two cells' curls of ``e``."""
        b = [np.einsum("eqai,ea->eqi", self.curls[s], e[self.edges[s]]) for s in (0, 1)]
        return (0.5 * (b[0] + b[1])).reshape(-1, 3)


def _enclosure_faces(prob: MagnetostaticProblem, body_name: str) -> list[_Face]:
    """The faces of the body's enclosure on ``prob``'s mesh (symmetry planes left out),
    cached on the problem; a moved problem reuses its reference problem's curls for the
    cells its motion did not change (``prob.changed_cells``)."""
    cache = prob.__dict__.setdefault("_enclosure_faces", {})
    if body_name in cache:
        return cache[body_name]
    base = getattr(prob, "reference_problem", None)
    refined = isinstance(prob.mesh, RefinedMesh)
    if base is not None and base is not prob and not refined:
        ref_faces = _enclosure_faces(base, body_name)
        faces = [f.with_geometry(prob.mesh, f, prob.changed_cells) for f in ref_faces]
        cache[body_name] = faces
        return faces
    geo, mesh = prob.geometry, prob.reference_mesh
    elo, ehi = geo.enclosure(prob.body(body_name))
    on_plane = {s.axis for s in mesh.symmetry}
    # on a symmetry axis the enclosure's lower half is the mirror image: start at the plane
    lo_idx = [0 if a in on_plane and elo[a] <= mesh.coords[a][0] else
              mesh.plane_index(a, elo[a]) for a in range(3)]
    hi_idx = [mesh.plane_index(a, ehi[a]) for a in range(3)]
    ranges = [np.arange(lo_idx[a], hi_idx[a]) for a in range(3)]
    g2, _ = gauss_points(2)
    nx, ny, _ = mesh.shape
    faces = []
    for axis in range(3):
        t1, t2 = _TANGENTS[axis]
        for index, outward in ((lo_idx[axis], -1.0), (hi_idx[axis], 1.0)):
            if index == 0 and axis in on_plane:
                continue  # a symmetry plane is not part of the closed surface
            cells, refs = [], []
            for side, xi in ((index - 1, 1.0), (index, 0.0)):
                ijk = list(ranges)
                ijk[axis] = np.array([side])
                ci, cj, ck = np.meshgrid(*ijk, indexing="ij")  # cell indices along x, y, z
                cells.append((ci + nx * (cj + ny * ck)).ravel())
                ref = np.zeros((len(g2), 3))
                ref[:, axis] = xi
                ref[:, t1], ref[:, t2] = g2[:, 0], g2[:, 1]
                refs.append(ref)
            if isinstance(prob.mesh, RefinedMesh):
                # a refined mesh (moved or not): its leaves, or the plane's finest squares
                leaves = prob.mesh.leaves_of_base(np.stack(cells))
                if np.any(leaves < 0):
                    faces.append(_refined_face(prob.mesh, axis, index, outward, ranges))
                    continue
                cells = list(leaves)
            faces.append(_Face(axis, outward, np.stack(cells), (refs[0], refs[1]))
                         .with_geometry(prob.mesh))
    cache[body_name] = faces
    return faces


def _refined_face(mesh: RefinedMesh, axis: int, index: int, outward: float,
                  ranges: list[np.ndarray]) -> _Face:
    """One enclosure face plane (structured plane ``index`` across the structured cells
    ``ranges``) on a locally refined mesh that has split cells there: the plane is cut into
    the squares of the finest level, each with its 2x2 Gauss points in the leaves on either
    side (the same face sums as :class:`_Face` of a structured mesh)."""
    n = 2 ** mesh.depth
    t1, t2 = _TANGENTS[axis]
    g2, w2 = gauss_points(2)
    grid = np.meshgrid(np.arange(ranges[t1][0] * n, (ranges[t1][-1] + 1) * n),
                       np.arange(ranges[t2][0] * n, (ranges[t2][-1] + 1) * n), indexing="ij")
    U, V = grid[0].ravel(), grid[1].ravel()
    m, nq = U.size, len(g2)
    cells = np.empty((2, m), dtype=np.int64)
    curls = np.empty((2, m, nq, 12, 3))
    points, nda = np.empty((m, nq, 3)), np.empty((m, nq, 3))
    cell_nodes = mesh.cell_nodes()
    for side in (0, 1):
        fine = np.empty((m, 3), dtype=np.int64)
        fine[:, axis], fine[:, t1], fine[:, t2] = index * n - 1 + side, U, V
        leaf = mesh._leaf_field[fine[:, 0], fine[:, 1], fine[:, 2]].astype(np.int64)
        cells[side] = leaf
        size = mesh.size[leaf]
        where = np.stack([size, U - mesh.origin[leaf, t1], V - mesh.origin[leaf, t2]], axis=1)
        groups, inverse = np.unique(where, axis=0, return_inverse=True)
        for k, (sz, du, dv) in enumerate(groups):
            rows = np.nonzero(inverse.ravel() == k)[0]
            ref = np.empty((nq, 3))
            ref[:, axis] = 1.0 - side
            ref[:, t1], ref[:, t2] = (du + g2[:, 0]) / sz, (dv + g2[:, 1]) / sz
            corners = mesh.nodes[cell_nodes[leaf[rows]]]
            curls[side, rows] = physical_curls(corners, ref)[0]
            if side == 0:
                J = jacobians(corners, ref)
                nda[rows] = (outward * np.cross(J[..., t1], J[..., t2])
                             * (w2 / float(sz) ** 2)[None, :, None])
                points[rows] = map_points(corners, ref)
    return _Face(axis, outward, cells, (np.empty((0, 3)), np.empty((0, 3))), curls,
                 mesh.cell_edges()[cells], points.reshape(-1, 3), nda.reshape(-1, 3))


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
    return force if derivative is None else derivative


def maxwell_force_and_derivative(sol: Solution, body_name: str,
                                 d_edges: np.ndarray | None = None, *, compiled: bool = True
                                 ) -> tuple[BodyForce, BodyForce | None]:
    """The stress-tensor force and moment, and (with ``d_edges``, free DOFs) their derivative
    along δA, from one pass over the enclosure's faces (the same numbers as two maxwell_force
    calls). ``compiled``: the face sums in :func:`cell_kernels.face_stress`; False: numpy
    broadcasting with explicitly mirrored points (the reference)."""
    prob = sol.problem
    geo, mesh = prob.geometry, prob.reference_mesh
    ref = geo.reference_point(prob.body(body_name)) + prob.pose.get(body_name, np.zeros(6))[:3]
    faces = _enclosure_faces(prob, body_name)
    if compiled:
        signs, offsets = _images(mesh.symmetry)
        out = np.zeros((4, 3))
        d_free = prob.cell_dofs(d_edges) if d_edges is not None else np.zeros(0)
        a_cells = prob.cell_dofs(sol.a)
        for face in faces:
            face_stress(face.curls, face.edges, face.nda, face.points, a_cells, d_free,
                        prob.pattern.free_index, signs, offsets, ref, d_edges is not None, out)
        return (BodyForce(out[0], out[1]),
                BodyForce(out[2], out[3]) if d_edges is not None else None)
    edges = [sol.edge_values()]
    if d_edges is not None:
        edges.append(prob._full(d_edges))
    P: list[np.ndarray] = []
    T: list[np.ndarray] = []
    dT: list[np.ndarray] = []
    for face in faces:
        B = face.field(edges[0])
        nda = face.nda
        bn = np.einsum("ni,ni->n", B, nda)
        T.append((B * bn[:, None] - 0.5 * np.einsum("ni,ni->n", B, B)[:, None] * nda) / MU0)
        if d_edges is not None:
            dB = face.field(edges[1])
            dbn = np.einsum("ni,ni->n", dB, nda)
            dT.append((dB * bn[:, None] + B * dbn[:, None]
                       - np.einsum("ni,ni->n", B, dB)[:, None] * nda) / MU0)
        P.append(face.points)
    result = [_resultant(np.concatenate(P), np.concatenate(tr), mesh.symmetry, ref)
              for tr in ((T, dT) if d_edges is not None else (T,))]
    return result[0], (result[1] if d_edges is not None else None)


def _resultant(points: np.ndarray, forces: np.ndarray, symmetry, ref: np.ndarray) -> BodyForce:
    """Sum of point forces (n, 3) at ``points`` (n, 3) with their symmetry images: force and
    moment about ``ref``."""
    pts, t = _mirror(points, forces, symmetry)
    return BodyForce(t.sum(axis=0), np.cross(pts - ref, t).sum(axis=0))


def _weight_gradients(prob: MagnetostaticProblem, body_name: str
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The cells where the body's weight g varies, and ∇g [1/m] at their Gauss points
    (m, q, 3), on ``prob``'s mesh (cached on the problem)."""
    cache = prob.__dict__.setdefault("_weight_gradients", {})
    if body_name not in cache:
        weights = prob.shared.weights.get(body_name)
        if weights is None:
            weights = node_weights(prob.reference_mesh, prob.geometry, prob.body(body_name))
            prob.shared.weights[body_name] = weights
        g_cells = weights[prob.mesh.cell_nodes()]
        cells = np.nonzero(np.any(g_cells != g_cells[:, :1], axis=1))[0]
        pts, _ = gauss_points()
        J = jacobians(prob.basis.corners[cells], pts)  # (m, q, 3, 3), ∂x_i/∂ξ_j
        # ∂g/∂ξ_j: the "Jacobian" of g interpolated as if it were a coordinate
        as_coordinate = np.zeros((cells.size, 8, 3))
        as_coordinate[..., 0] = g_cells[cells]
        dg_ref = jacobians(as_coordinate, pts)[:, :, 0, :]
        grad = np.linalg.solve(np.swapaxes(J, 2, 3), dg_ref[..., None])[..., 0]
        cache[body_name] = (cells, grad)
    return cache[body_name]


def volume_force(sol: Solution, body_name: str,
                 d_edges: np.ndarray | None = None) -> BodyForce:
    """Force [N] and moment [N m] on a body from the weighted-volume Maxwell stress:
    F = -∫ T ∇g dV, M = -∫ (r - r_ref) × T ∇g dV, T = (B Bᵀ - ½ |B|² I) / μ0, over the cells
    where the body's motion weight g varies (air between its enclosure and the nearest other
    part: :func:`motion.body_weights` refuses any other layout).

    With ``d_edges`` (a field increment δA on the free DOFs, e.g. ∂A/∂i), the derivative of
    force and moment along it instead (T is quadratic in B: δT from B and δB)."""
    prob = sol.problem
    ref = (prob.geometry.reference_point(prob.body(body_name))
           + prob.pose.get(body_name, np.zeros(6))[:3])
    cells, grad = _weight_gradients(prob, body_name)
    B, dx = sol.B[cells], prob.basis.dx[cells]
    bg = np.einsum("eqi,eqi->eq", B, grad)
    if d_edges is None:
        bb = np.einsum("eqi,eqi->eq", B, B)
        t = B * bg[..., None] - 0.5 * bb[..., None] * grad
    else:
        d_full = prob._full(np.asarray(d_edges, float))
        dB = np.einsum("eqai,ea->eqi", prob.basis.curls[cells], d_full[prob.basis.dofs[cells]])
        dbg = np.einsum("eqi,eqi->eq", dB, grad)
        bdb = np.einsum("eqi,eqi->eq", B, dB)
        t = dB * bg[..., None] + B * dbg[..., None] - bdb[..., None] * grad
    t = -t * (dx / MU0)[..., None]
    return _resultant(prob.basis.points[cells].reshape(-1, 3), t.reshape(-1, 3),
                      prob.reference_mesh.symmetry, ref)


def _images(symmetry) -> tuple[np.ndarray, np.ndarray]:
    """The symmetry images as p -> s ∘ p + o (polar vectors t -> s ∘ t): (signs, offsets),
    (2^k, 3) each, the identity first; the same set :func:`_mirror` builds point by point."""
    signs, offsets = [np.ones(3)], [np.zeros(3)]
    for s in symmetry:
        for sg, of in list(zip(signs, offsets, strict=True)):
            sg2, of2 = sg.copy(), of.copy()
            sg2[s.axis], of2[s.axis] = -sg[s.axis], 2 * s.value - of[s.axis]
            signs.append(sg2)
            offsets.append(of2)
    return np.array(signs), np.array(offsets)


def body_forces(sol: Solution, method: str = "mst") -> dict[str, BodyForce]:
    """Force and moment on every body by ``method`` (one of ``FORCE_METHODS``)."""
    if method == "mst":
        return {b.name: maxwell_force(sol, b.name) for b in sol.problem.geometry.bodies}
    if method == "volume":
        return {b.name: volume_force(sol, b.name) for b in sol.problem.geometry.bodies}
    if method == "virtual-work":
        return {b.name: virtual_work_body_force(sol, b.name)
                for b in sol.problem.geometry.bodies}
    raise ConfigError(f"force method: expected one of {', '.join(FORCE_METHODS)}; "
                      f"found {method!r}")


def virtual_work_body_force(sol: Solution, body_name: str) -> BodyForce:
    """Force and moment on a body by :func:`virtual_work_force`, component by component:
    those a symmetry plane fixes (translation along its normal, rotation about another axis)
    are zero by symmetry and not computed. Steps: ``_VW_STEP_FRACTION`` of the mesh's smallest
    cell edge (m) and of that edge over the body's largest extent (rad)."""
    prob = sol.problem
    mesh = prob.reference_mesh
    blo, bhi = prob.geometry.body_bounds(prob.body(body_name))
    step = _VW_STEP_FRACTION * min(float(np.min(np.diff(c))) for c in mesh.coords)
    steps = [step] * 3 + [step / float(np.max(bhi - blo))] * 3
    normals = {s.axis for s in mesh.symmetry}
    values = np.zeros(6)
    for k in range(6):
        fixed = (k < 3 and k in normals) or (k >= 3 and any(a != k - 3 for a in normals))
        if not fixed:
            values[k] = virtual_work_force(prob, sol, body_name, k, steps[k])
    return BodyForce(values[:3], values[3:])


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
        sol = moved.solve(base.currents_A, a0=base.a, rtol=_VW_RTOL)
        values.append(sol.coenergy_J())
    return (values[0] - values[1]) / (2.0 * delta)
