"""The rig's pad: a U-shaped electromagnet above a simplified UIC 60 rail head.

Frame: rail head top at y = 0, pad face at y = gap; x along the rail, z lateral, both centred.
Pad (defaults, the same as the rig configuration's magnetic-circuit pad): two pole shoes
123.3 mm long (x) × 30 mm wide (z), so each pole face is 0.0037 m² (Table 2's A_g),
separated by a 12 mm slot, so the pad is as wide as the 72 mm rail head; 45 mm high, joined
by a 25 mm yoke. The 95-turn winding (Table 2) is wound around the yoke (axis z): its lower
side lies in the slot, its upper side over the yoke, its ends beyond the yoke's ends; 12 mm
radial build, 1.5 mm clearance. Pad iron: M-19 (3 % Si) steel; rail:
1018 steel (no published B-H curve of R260 rail steel).

Rail simplification: UIC 60 head as a 72 mm × 51 mm box (the crown radii and the side tapers
are ignored, a flat top), the web as a 16.5 mm box, 60 mm deep (the foot, 120 mm further down,
carries no flux of the pad and is left out); a rail fraction 300 mm long.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..materials import BHCurve
from .geometry import Body, Box, Coil, Geometry, Material, SymmetryPlane
from .mesh import MeshControls

__all__ = ["PadGeometry", "air_gap_m", "gap_warning", "pad_geometry", "data_path"]


def data_path(name: str) -> Path:
    """A B-H table by file name in the package's data (``magbrake_sim/data/<name>``)."""
    packaged = Path(__file__).resolve().parent.parent / "data" / name
    if not packaged.is_file():
        raise ConfigError(f"B-H table {name!r} not found in the package data "
                          f"({packaged.parent})")
    return packaged


def air_gap_m(pad: "PadGeometry", gap_m: float) -> float:
    """The magnetic air gap of a pad whose face is ``gap_m`` above the rail (the mechanics'
    gap, ≤ 0 in contact): the residual air of the touching rough faces, ``contact_gap_m``,
    plus the separation, as the magnetic circuit's residual gap g0 (so the field and the force
    are smooth functions of the gap from contact on). In contact (penetrations of a few µm
    under the penalty contact) the air gap is the residual one."""
    return pad.contact_gap_m + max(float(gap_m), 0.0)


@dataclass(frozen=True)
class PadGeometry:
    """Parameters of one pad and its rail fraction [m]; all defaults documented above."""

    pad_length_m: float = 0.1233
    pole_width_m: float = 0.030
    slot_width_m: float = 0.012
    pole_height_m: float = 0.045
    yoke_height_m: float = 0.025
    turns: float = 95.0
    coil_thickness_m: float = 0.012
    coil_clearance_m: float = 0.0015
    rail_head_width_m: float = 0.072
    rail_head_height_m: float = 0.051
    rail_web_thickness_m: float = 0.0165
    rail_web_height_m: float = 0.060
    rail_length_m: float = 0.300
    air_margin_m: float = 0.08  # far boundary distance from the parts
    enclosure_margin_m: float = 0.005  # Maxwell-stress surface distance from the pad/rail
    contact_gap_m: float = 1e-4  # residual air of touching rough faces (see air_gap_m)
    pad_bh_csv: str = "bh_m19_silicon_steel.csv"
    rail_bh_csv: str = "bh_1018_carbon_steel.csv"
    pad_mu_r: float | None = None  # linear pad iron instead of the B-H curve
    rail_mu_r: float | None = None
    symmetry: str = "quarter"  # quarter, half (z = 0 plane) or full
    # in-the-loop resolution (~26 k DOFs for the quarter model); benchmarks/results_fem.md
    # gives the change against finer meshes
    min_size_m: float = 0.004
    max_size_m: float = 0.04
    growth_rate: float = 1.6

    @property
    def pole_area_m2(self) -> float:
        return self.pad_length_m * self.pole_width_m

    def mesh_controls(self) -> MeshControls:
        return MeshControls(self.min_size_m, self.max_size_m, self.growth_rate)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "pad geometry") -> "PadGeometry":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"{where}: unknown keys {unknown}; known: {sorted(known)}")
        try:
            values: dict[str, Any] = {
                k: (v if k in ("pad_bh_csv", "rail_bh_csv", "symmetry") or v is None
                    else float(v)) for k, v in data.items()}
            return cls(**values)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def replace(self, **changes: Any) -> "PadGeometry":
        return replace(self, **changes)


def _material(name: str, csv: str, mu_r: float | None) -> Material:
    if mu_r is not None:
        return Material(name, "linear", mu_r=float(mu_r))
    path = Path(csv)
    if not path.is_absolute():
        path = data_path(csv)
    return Material(name, "nonlinear", bh=BHCurve.from_csv(path))


def gap_warning(p: PadGeometry, gap_m: float) -> str | None:
    """The message for a magnetic air gap below the pad's ``contact_gap_m`` (which
    :func:`pad_geometry` uses instead), else None."""
    if 0 <= gap_m < p.contact_gap_m:
        return (f"pad gap_m {gap_m:g} m is below contact_gap_m {p.contact_gap_m:g} m (the "
                f"residual air gap of touching faces); solving at {p.contact_gap_m:g} m")
    return None


def pad_geometry(p: PadGeometry, gap_m: float, current_A: float = 0.0) -> Geometry:
    """Geometry of one pad at magnetic air gap ``gap_m`` (at least ``contact_gap_m``:
    :func:`gap_warning` says when it is raised) over its rail; the models call it with
    :func:`air_gap_m` of the mechanics' gap."""
    if gap_m < 0:
        raise ConfigError(f"pad: expected gap_m >= 0, found {gap_m}")
    g = max(float(gap_m), p.contact_gap_m)
    L, wp, s = p.pad_length_m, p.pole_width_m, p.slot_width_m
    hp, hy, c, t = p.pole_height_m, p.yoke_height_m, p.coil_clearance_m, p.coil_thickness_m
    zo = s / 2 + wp
    boxes = [
        Box("pole_neg", (-L / 2, g, -zo), (L / 2, g + hp, -s / 2), "pad_steel"),
        Box("pole_pos", (-L / 2, g, s / 2), (L / 2, g + hp, zo), "pad_steel"),
        Box("yoke", (-L / 2, g + hp, -zo), (L / 2, g + hp + hy, zo), "pad_steel"),
    ]
    wh, hh = p.rail_head_width_m, p.rail_head_height_m
    tw, hw, Lr = p.rail_web_thickness_m, p.rail_web_height_m, p.rail_length_m
    boxes += [Box("rail_head", (-Lr / 2, -hh, -wh / 2), (Lr / 2, 0.0, wh / 2), "rail_steel"),
              Box("rail_web", (-Lr / 2, -hh - hw, -tw / 2), (Lr / 2, -hh, tw / 2), "rail_steel")]
    if c + t >= hp - 0.002:
        raise ConfigError("pad: the winding does not fit in the slot above the pole faces")
    inner = ((-L / 2 - c, g + hp - c), (L / 2 + c, g + hp + hy + c))
    outer = ((-L / 2 - c - t, g + hp - c - t), (L / 2 + c + t, g + hp + hy + c + t))
    coil = Coil("winding", 2, inner, outer, (-s / 2 + c, s / 2 - c), p.turns, current_A,
                body="pad")
    m = p.enclosure_margin_m
    pad_lo = np.array([-L / 2 - c - t - m, g / 2, -zo - m])
    pad_hi = np.array([L / 2 + c + t + m, g + hp + hy + c + t + m, zo + m])
    rail_lo = np.array([-Lr / 2 - m, -hh - hw - m, -wh / 2 - m])
    rail_hi = np.array([Lr / 2 + m, g / 2, wh / 2 + m])
    bodies = [Body("pad", ("pole_neg", "pole_pos", "yoke"), (tuple(pad_lo), tuple(pad_hi)),
                   (0.0, g, 0.0)),
              Body("rail", ("rail_head", "rail_web"), (tuple(rail_lo), tuple(rail_hi)),
                   (0.0, 0.0, 0.0))]
    a = p.air_margin_m
    lo = np.minimum(pad_lo, rail_lo) - a
    hi = np.maximum(pad_hi, rail_hi) + a
    sym = {"quarter": [SymmetryPlane(0), SymmetryPlane(2)], "half": [SymmetryPlane(2)],
           "full": []}
    if p.symmetry not in sym:
        raise ConfigError(f"pad: symmetry must be quarter, half or full; found {p.symmetry!r}")
    # a symmetric far boundary about x = 0 and z = 0
    ext = np.maximum(np.abs(lo), np.abs(hi))
    lo[[0, 2]], hi[[0, 2]] = -ext[[0, 2]], ext[[0, 2]]
    materials = {"air": Material("air"),
                 "pad_steel": _material("pad_steel", p.pad_bh_csv, p.pad_mu_r),
                 "rail_steel": _material("rail_steel", p.rail_bh_csv, p.rail_mu_r)}
    # the planes x = 0 and z = 0 are always mesh planes, so half and quarter models are exact
    # restrictions of the full model's mesh
    return Geometry(materials, boxes, [coil], bodies, (tuple(lo), tuple(hi)), sym[p.symmetry],
                    planes=[[0.0], [], [0.0]], name=f"pad@{g * 1e3:.3f}mm")
