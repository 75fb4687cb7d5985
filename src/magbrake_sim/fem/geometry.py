"""Geometry of a magnetostatic problem: axis-aligned boxes of material, rectangular coils,
bodies (named sets of boxes on which force and moment are wanted), a far boundary and
symmetry planes. Pure data plus validation; no meshing here.

Coordinates are in metres in the rail frame (x along the rail, y up, z = x × y).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..errors import ConfigError
from ..materials import MU0, BHCurve

__all__ = ["Material", "Box", "Coil", "Body", "SymmetryPlane", "Geometry", "AXES", "axis_index"]

AXES = ("x", "y", "z")
# Transverse (u, v) axes of a coil around axis w, in the cyclic order that makes (u, v, w)
# right-handed, so a positive current circulates counter-clockwise seen from +w.
_TRANSVERSE = {0: (1, 2), 1: (2, 0), 2: (0, 1)}
_OVERLAP_TOL_M3 = 1e-15  # overlap volumes below this are touching faces, not overlaps
# default enclosure: largest face margin as a fraction of the body's largest extent, and how
# often the margins are halved to clear obstacles beside the faces
_DEFAULT_MARGIN_FRACTION = 0.1
_DEFAULT_MARGIN_HALVINGS = 12


def axis_index(axis: str | int, where: str = "axis") -> int:
    if isinstance(axis, (int, np.integer)) and 0 <= int(axis) < 3:
        return int(axis)
    if isinstance(axis, str) and axis.lower() in AXES:
        return AXES.index(axis.lower())
    raise ConfigError(f"{where}: expected one of x, y, z; found {axis!r}")


@dataclass(frozen=True)
class Material:
    """``kind`` is ``air``, ``linear`` (relative permeability ``mu_r``) or ``nonlinear``
    (``bh``)."""

    name: str
    kind: str = "air"
    mu_r: float = 1.0
    bh: BHCurve | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("air", "linear", "nonlinear"):
            raise ConfigError(f"material {self.name}: expected kind air, linear or nonlinear; "
                              f"found {self.kind!r}")
        if self.kind == "linear" and not (self.mu_r >= 1.0 and np.isfinite(self.mu_r)):
            raise ConfigError(f"material {self.name}: expected mu_r >= 1, found {self.mu_r}")
        if self.kind == "nonlinear" and self.bh is None:
            raise ConfigError(f"material {self.name}: a nonlinear material needs a B-H curve")

    @property
    def is_magnetic(self) -> bool:
        return self.kind != "air"

    @property
    def nu_reference(self) -> float:
        """Reluctivity [m/H] for the first linear solve (initial permeability for B-H data)."""
        if self.kind == "air":
            return 1.0 / MU0
        if self.kind == "linear":
            return 1.0 / (MU0 * self.mu_r)
        assert self.bh is not None
        return float(self.bh.slopes[0])

    def key(self) -> tuple:
        """Hashable description (for caches)."""
        if self.bh is None:
            return (self.name, self.kind, float(self.mu_r))
        return (self.name, self.kind, tuple(self.bh.nodes_b.round(12)),
                tuple(self.bh.nodes_h.round(9)))


@dataclass(frozen=True)
class Box:
    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    material: str

    def __post_init__(self) -> None:
        lo = tuple(float(v) for v in self.lo)
        hi = tuple(float(v) for v in self.hi)
        if len(lo) != 3 or len(hi) != 3 or any(b <= a for a, b in zip(lo, hi, strict=True)):
            raise ConfigError(f"box {self.name}: expected lo < hi in x, y and z; "
                              f"found lo={lo}, hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    def volume_m3(self) -> float:
        return float(np.prod(np.subtract(self.hi, self.lo)))


def overlap_volume_m3(a_lo, a_hi, b_lo, b_hi) -> float:
    d = np.minimum(a_hi, b_hi) - np.maximum(a_lo, b_lo)
    return float(np.prod(np.clip(d, 0.0, None)))


def _inside(lo, hi, outer_lo, outer_hi, strict: bool) -> bool:
    lo, hi, olo, ohi = map(np.asarray, (lo, hi, outer_lo, outer_hi))
    if strict:
        return bool(np.all(lo > olo) and np.all(hi < ohi))
    return bool(np.all(lo >= olo) and np.all(hi <= ohi))


@dataclass(frozen=True)
class Coil:
    """Rectangular winding around ``axis``: ``inner`` and ``outer`` are rectangles
    ((u0, v0), (u1, v1)) in the transverse coordinates (for axis z: (x, y); x: (y, z);
    y: (z, x)), ``extent`` = (w0, w1) along the axis. Uniform current density on each side."""

    name: str
    axis: int
    inner: tuple[tuple[float, float], tuple[float, float]]
    outer: tuple[tuple[float, float], tuple[float, float]]
    extent: tuple[float, float]
    turns: float
    current_A: float = 0.0
    body: str | None = None  # the coil moves with this body

    def __post_init__(self) -> None:
        inner = np.asarray(self.inner, dtype=float)
        outer = np.asarray(self.outer, dtype=float)
        ext = np.asarray(self.extent, dtype=float)
        if inner.shape != (2, 2) or outer.shape != (2, 2) or ext.shape != (2,):
            raise ConfigError(f"coil {self.name}: inner/outer must be [[u0, v0], [u1, v1]] and "
                              f"extent [w0, w1]")
        if not (np.all(outer[0] < inner[0]) and np.all(inner[1] < outer[1])
                and np.all(inner[0] < inner[1]) and ext[0] < ext[1]):
            raise ConfigError(f"coil {self.name}: expected outer rectangle strictly around the "
                              f"inner one and extent w0 < w1; found inner={inner.tolist()}, "
                              f"outer={outer.tolist()}, extent={ext.tolist()}")
        if not self.turns > 0:
            raise ConfigError(f"coil {self.name}: expected turns > 0, found {self.turns}")
        object.__setattr__(self, "inner", tuple(map(tuple, inner.tolist())))
        object.__setattr__(self, "outer", tuple(map(tuple, outer.tolist())))
        object.__setattr__(self, "extent", tuple(ext.tolist()))

    @property
    def uvw(self) -> tuple[int, int, int]:
        u, v = _TRANSVERSE[self.axis]
        return u, v, self.axis

    def side_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The winding as four boxes (lo, hi) in x, y, z (for overlap checks and meshing)."""
        (iu0, iv0), (iu1, iv1) = self.inner
        (ou0, ov0), (ou1, ov1) = self.outer
        u, v, w = self.uvw
        boxes = []
        for (a0, a1), (b0, b1) in (((ou0, iu0), (ov0, ov1)), ((iu1, ou1), (ov0, ov1)),
                                   ((iu0, iu1), (ov0, iv0)), ((iu0, iu1), (iv1, ov1))):
            lo, hi = np.zeros(3), np.zeros(3)
            lo[u], hi[u], lo[v], hi[v] = a0, a1, b0, b1
            lo[w], hi[w] = self.extent
            boxes.append((lo, hi))
        return boxes

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        u, v, w = self.uvw
        lo, hi = np.zeros(3), np.zeros(3)
        lo[[u, v]], hi[[u, v]] = self.outer[0], self.outer[1]
        lo[w], hi[w] = self.extent
        return lo, hi

    def faces(self) -> list[list[float]]:
        """Coordinates per axis where the winding's current density changes (mesh planes)."""
        u, v, w = self.uvw
        out: list[list[float]] = [[], [], []]
        out[u] = [self.outer[0][0], self.inner[0][0], self.inner[1][0], self.outer[1][0]]
        out[v] = [self.outer[0][1], self.inner[0][1], self.inner[1][1], self.outer[1][1]]
        out[w] = list(self.extent)
        return out

    def turn_density(self, points_m: np.ndarray) -> np.ndarray:
        """τ [turns/m] (n, 3) with curl τ = J / i: ψ = ∫ B·τ dV and the source is i τ.

        τ points along the axis; it is N/h in the hole, falls linearly across the winding
        to zero at the outer rectangle (normalised depth, so each side carries N i).
        """
        p = np.asarray(points_m, dtype=float)
        u, v, w = self.uvw
        (iu0, iv0), (iu1, iv1) = self.inner
        (ou0, ov0), (ou1, ov1) = self.outer
        pu, pv, pw = p[..., u], p[..., v], p[..., w]
        depth = np.maximum.reduce([(iu0 - pu) / (iu0 - ou0), (pu - iu1) / (ou1 - iu1),
                                   (iv0 - pv) / (iv0 - ov0), (pv - iv1) / (ov1 - iv1)])
        height = self.extent[1] - self.extent[0]
        inside = (pw >= self.extent[0]) & (pw <= self.extent[1])
        tau = np.zeros(p.shape)
        tau[..., w] = np.where(inside, self.turns / height * np.clip(1.0 - depth, 0.0, 1.0), 0.0)
        return tau


@dataclass(frozen=True)
class Body:
    """Boxes (and coils, through ``Coil.body``) on which force and moment are computed, by the
    Maxwell stress tensor on the faces of ``enclosure`` (a box in air around the body; None:
    :meth:`Geometry.default_enclosure`)."""

    name: str
    boxes: tuple[str, ...]
    enclosure: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    reference_point_m: tuple[float, float, float] | None = None  # moments are about this point


@dataclass(frozen=True)
class SymmetryPlane:
    """Mirror plane ``axis = value``. ``kind``: ``flux_normal`` (B normal to the plane, n×H = 0,
    natural for A) or ``flux_tangent`` (B·n = 0, n×A = 0). ``None``: inferred from the coils."""

    axis: int
    value: float = 0.0
    kind: str | None = None


@dataclass
class Geometry:
    materials: dict[str, Material]
    boxes: list[Box]
    coils: list[Coil]
    bodies: list[Body]
    domain: tuple[tuple[float, float, float], tuple[float, float, float]]
    symmetry: list[SymmetryPlane] = field(default_factory=list)
    refine_faces: list[list[float]] = field(default_factory=lambda: [[], [], []])
    planes: list[list[float]] = field(default_factory=lambda: [[], [], []])  # extra mesh planes
    name: str = "geometry"

    def __post_init__(self) -> None:
        if "air" not in self.materials:
            self.materials["air"] = Material("air", "air")
        lo, hi = (tuple(map(float, p)) for p in self.domain)
        if len(lo) != 3 or len(hi) != 3:
            raise ConfigError(f"geometry {self.name}: domain: expected lo and hi in x, y and z; "
                              f"found {self.domain}")
        self.domain = (lo, hi)

    # --- derived -------------------------------------------------------------------------
    def box(self, name: str) -> Box:
        for b in self.boxes:
            if b.name == name:
                return b
        raise ConfigError(f"geometry {self.name}: no box named {name!r}")

    def body_bounds(self, body: Body) -> tuple[np.ndarray, np.ndarray]:
        los = [np.array(self.box(n).lo) for n in body.boxes]
        his = [np.array(self.box(n).hi) for n in body.boxes]
        for c in self.coils:
            if c.body == body.name:
                lo, hi = c.bounds()
                los.append(lo)
                his.append(hi)
        return np.min(los, axis=0), np.max(his, axis=0)

    def enclosure(self, body: Body) -> tuple[np.ndarray, np.ndarray]:
        """The body's force enclosure: the one given, else :meth:`default_enclosure`."""
        if body.enclosure is not None:
            return np.array(body.enclosure[0], float), np.array(body.enclosure[1], float)
        return self.default_enclosure(body)

    def _obstacles(self, body: Body) -> list[tuple[np.ndarray, np.ndarray]]:
        """Boxes (lo, hi) an enclosure of ``body`` must stay out of: the other magnetic boxes
        and the windings of coils that do not move with it (a coil's hole is air)."""
        out = [(np.array(b.lo), np.array(b.hi)) for b in self.boxes
               if b.name not in body.boxes and self.materials[b.material].is_magnetic]
        for c in self.coils:
            if c.body != body.name:
                out += c.side_boxes()
        return out

    def default_enclosure(self, body: Body) -> tuple[np.ndarray, np.ndarray]:
        """An enclosure in the air around the body: each face of the body's bounds moved out
        by half the clearance to the nearest obstacle in front of it (other magnetic boxes,
        other coils' windings, the far boundary), at most ``_DEFAULT_MARGIN_FRACTION`` of the
        body's largest extent, so that cells fit on both sides of the surface. Margins
        that would make the enclosure reach an obstacle beside a face are halved until it
        does not."""
        blo, bhi = self.body_bounds(body)
        dlo, dhi = np.array(self.domain[0], float), np.array(self.domain[1], float)
        obstacles = self._obstacles(body)
        cap = _DEFAULT_MARGIN_FRACTION * float(np.max(bhi - blo))
        margin = np.empty((2, 3))  # [side, axis]: side 0 below lo, side 1 above hi
        for a in range(3):
            t = [k for k in range(3) if k != a]
            below, above = [blo[a] - dlo[a]], [dhi[a] - bhi[a]]
            for lo, hi in obstacles:
                # obstacles whose cross-section overlaps the body's, in front of a face
                if np.all(lo[t] < bhi[t]) and np.all(hi[t] > blo[t]):
                    if hi[a] <= blo[a]:
                        below.append(blo[a] - hi[a])
                    elif lo[a] >= bhi[a]:
                        above.append(lo[a] - bhi[a])
            margin[0, a], margin[1, a] = min(0.5 * min(below), cap), min(0.5 * min(above), cap)
        if np.any(margin <= 0):
            raise ConfigError(f"body {body.name}: no air around it for a force enclosure (it "
                              f"touches another magnetic part, a winding or the far boundary); "
                              f"give bodies[].enclosure")
        for _ in range(_DEFAULT_MARGIN_HALVINGS):
            elo, ehi = blo - margin[0], bhi + margin[1]
            hit = [(lo, hi) for lo, hi in obstacles
                   if overlap_volume_m3(lo, hi, elo, ehi) > _OVERLAP_TOL_M3]
            if not hit:
                return elo, ehi
            for lo, hi in hit:  # halve the margins of the faces the obstacle lies beyond
                margin[0, hi <= blo] *= 0.5
                margin[1, lo >= bhi] *= 0.5
        raise ConfigError(f"body {body.name}: no force enclosure in the air around it found; "
                          f"give bodies[].enclosure")

    def reference_point(self, body: Body) -> np.ndarray:
        if body.reference_point_m is not None:
            return np.array(body.reference_point_m, float)
        lo, hi = self.body_bounds(body)
        return 0.5 * (lo + hi)

    def symmetry_kinds(self) -> list[SymmetryPlane]:
        """Symmetry planes with their kind inferred from the coils where not given: a plane
        normal to a coil's axis is flux_normal, a plane containing the axis flux_tangent."""
        out = []
        for s in self.symmetry:
            kind = s.kind
            if kind is None:
                kinds = {"flux_normal" if c.axis == s.axis else "flux_tangent" for c in self.coils}
                if len(kinds) != 1:
                    raise ConfigError(f"geometry {self.name}: cannot infer the kind of symmetry "
                                      f"plane {AXES[s.axis]}={s.value} from the coils; give kind")
                kind = kinds.pop()
            if kind not in ("flux_normal", "flux_tangent"):
                raise ConfigError(f"symmetry plane {AXES[s.axis]}={s.value}: expected kind "
                                  f"flux_normal or flux_tangent, found {kind!r}")
            out.append(SymmetryPlane(s.axis, s.value, kind))
        return out

    def key(self) -> tuple:
        """Hashable description of everything that changes the solution (for caches)."""
        return (tuple(sorted(m.key() for m in self.materials.values())),
                tuple((b.name, b.lo, b.hi, b.material) for b in self.boxes),
                tuple((c.name, c.axis, c.inner, c.outer, c.extent, c.turns, c.body)
                      for c in self.coils),
                tuple((b.name, b.boxes, b.enclosure, b.reference_point_m) for b in self.bodies),
                self.domain, tuple((s.axis, s.value, s.kind) for s in self.symmetry),
                tuple(tuple(f) for f in self.refine_faces), tuple(tuple(f) for f in self.planes))

    # --- validation ----------------------------------------------------------------------
    def validate(self) -> None:
        """Raise ConfigError naming the offending parts when the geometry is not solvable."""
        dlo, dhi = np.array(self.domain[0]), np.array(self.domain[1])
        if np.any(dhi <= dlo):
            raise ConfigError(f"geometry {self.name}: domain lo must be below hi")
        for b in self.boxes:
            if b.material not in self.materials:
                raise ConfigError(f"box {b.name}: unknown material {b.material!r}; known: "
                                  f"{sorted(self.materials)}")
            if not _inside(b.lo, b.hi, dlo, dhi, strict=True):
                raise ConfigError(f"box {b.name}: must lie strictly inside the far boundary "
                                  f"{self.domain}")
        for i, a in enumerate(self.boxes):
            for b in self.boxes[i + 1:]:
                if a.material != b.material and overlap_volume_m3(
                        a.lo, a.hi, b.lo, b.hi) > _OVERLAP_TOL_M3:
                    raise ConfigError(f"boxes {a.name} ({a.material}) and {b.name} "
                                      f"({b.material}) overlap with different materials")
        solid = [b for b in self.boxes if self.materials[b.material].is_magnetic]
        for c in self.coils:
            clo, chi = c.bounds()
            if not _inside(clo, chi, dlo, dhi, strict=True):
                raise ConfigError(f"coil {c.name}: must lie strictly inside the far boundary")
            for lo, hi in c.side_boxes():
                for b in solid:
                    if overlap_volume_m3(lo, hi, b.lo, b.hi) > _OVERLAP_TOL_M3:
                        raise ConfigError(f"coil {c.name} crosses magnetic box {b.name} "
                                          f"({b.material}); windings must lie in air")
        names = {b.name for b in self.boxes}
        for body in self.bodies:
            missing = [n for n in body.boxes if n not in names]
            if missing:
                raise ConfigError(f"body {body.name}: unknown boxes {missing}")
            self._validate_enclosure(body, solid)
        self._validate_symmetry()

    def _validate_enclosure(self, body: Body, solid: Sequence[Box]) -> None:
        elo, ehi = self.enclosure(body)
        blo, bhi = self.body_bounds(body)
        # A face on a symmetry plane is not part of the integration surface, so the body may
        # touch it there.
        open_lo = np.zeros(3, bool)
        for s in self.symmetry:
            if np.isclose(elo[s.axis], s.value) and np.isclose(blo[s.axis], s.value):
                open_lo[s.axis] = True
        ok_lo = np.where(open_lo, blo >= elo, blo > elo)
        if not (np.all(ok_lo) and np.all(bhi < ehi)):
            raise ConfigError(f"body {body.name} is not enclosed by air: its bounds "
                              f"{blo.tolist()}..{bhi.tolist()} reach its enclosure "
                              f"{elo.tolist()}..{ehi.tolist()}")
        dlo, dhi = np.array(self.domain[0]), np.array(self.domain[1])
        if not (np.all(elo >= dlo) and np.all(ehi < dhi)):
            raise ConfigError(f"body {body.name}: enclosure must lie inside the far boundary")
        for b in solid:
            if b.name in body.boxes:
                continue
            if overlap_volume_m3(b.lo, b.hi, elo, ehi) > _OVERLAP_TOL_M3:
                raise ConfigError(f"body {body.name} is not enclosed by air: box {b.name} "
                                  f"({b.material}) reaches into its enclosure")
        for c in self.coils:
            if c.body == body.name:
                continue
            # the winding, not the hole: a body may sit inside another body's coil
            if any(overlap_volume_m3(lo, hi, elo, ehi) > _OVERLAP_TOL_M3
                   for lo, hi in c.side_boxes()):
                raise ConfigError(f"body {body.name}: the winding of coil {c.name} (of "
                                  f"{'no body' if c.body is None else 'body ' + c.body}) "
                                  f"reaches into its enclosure {elo.tolist()}..{ehi.tolist()}")

    def _validate_symmetry(self) -> None:
        for s in self.symmetry_kinds():
            a = s.axis

            def mirror(lo, hi, a: int = a, value: float = s.value):
                """The box (lo, hi) mirrored about the plane x_a = value."""
                lo2, hi2 = np.array(lo, float), np.array(hi, float)
                lo2[a], hi2[a] = 2 * value - hi[a], 2 * value - lo[a]
                return lo2, hi2

            dlo, dhi = mirror(*self.domain)
            if not (np.allclose(dlo, self.domain[0]) and np.allclose(dhi, self.domain[1])):
                raise ConfigError(f"symmetry {AXES[a]}={s.value}: the far boundary is not "
                                  f"symmetric about it")
            for b in self.boxes:
                lo, hi = mirror(b.lo, b.hi)
                if not any(o.material == b.material and np.allclose(o.lo, lo, atol=1e-12)
                           and np.allclose(o.hi, hi, atol=1e-12) for o in self.boxes):
                    raise ConfigError(f"symmetry {AXES[a]}={s.value}: box {b.name} has no mirror "
                                      f"image of the same material")
            for c in self.coils:
                lo, hi = c.bounds()
                mlo, mhi = mirror(lo, hi)
                if not (np.allclose(mlo, lo, atol=1e-12) and np.allclose(mhi, hi, atol=1e-12)):
                    raise ConfigError(f"symmetry {AXES[a]}={s.value}: coil {c.name} is not "
                                      f"symmetric about it")

    # --- variants -------------------------------------------------------------------------
    def with_currents(self, currents_A: dict[str, float]) -> "Geometry":
        coils = [replace(c, current_A=float(currents_A.get(c.name, c.current_A)))
                 for c in self.coils]
        return replace(self, coils=coils)
