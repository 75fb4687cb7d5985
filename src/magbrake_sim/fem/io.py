"""Geometry files (YAML) for ``magbrake fem solve``, and the pad geometry read from a rig file.

A geometry file is either explicit::

    materials: {steel: {kind: nonlinear, bh_csv: bh_m19_silicon_steel.csv}, ...}
    boxes:   [{name, lo: [x, y, z], hi: [x, y, z], material}, ...]
    coils:   [{name, axis: z, inner: [[u0, v0], [u1, v1]], outer: [[...], [...]],
               extent: [w0, w1], turns, current_A, body}, ...]
    bodies:  [{name, boxes: [...], enclosure: {lo: [...], hi: [...]}, reference_point_m}, ...]
             # enclosure optional: derived in the air around the body (Geometry.enclosure)
    domain:  {lo: [...], hi: [...]}             # far boundary, n × A = 0
    symmetry: [{axis: x}, {axis: z, kind: flux_normal}]   # kind inferred from coils if absent
    mesh:    {min_size_m, max_size_m, growth_rate, min_cells_per_interval, memory_fraction,
              refine: [{lo: [x, y, z], hi: [x, y, z], levels: 1}, ...]}
             # refine: cells overlapping each box split into 8, levels times (hanging nodes)
    solver:  {backend: superlu, rtol: 2.5e-6, max_iterations: 30}

or parametric, ``pad: {gap_m: 0.001, current_A: 5, <PadGeometry keys>}`` (see pad.py); there
``gap_m`` is the magnetic air gap between the pole faces and the rail head (at least
``contact_gap_m``; the simulation's mechanical gap y maps to ``contact_gap_m + max(y, 0)``,
:func:`pad.air_gap_m`).
B-H file names are looked up next to the YAML file, then in the package data / shared data.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal, overload

import yaml

from ..errors import ConfigError
from ..materials import BHCurve
from .geometry import Body, Box, Coil, Geometry, Material, SymmetryPlane, axis_index
from .mesh import MeshControls, RefineRegion
from .pad import PadGeometry, data_path, gap_warning, pad_geometry

__all__ = ["GeometryFile", "checked_controls", "refine_regions", "load_geometry_file",
           "pad_from_config", "pad_from_rig_file", "read_yaml"]


@dataclass
class GeometryFile:
    geometry: Geometry
    controls: MeshControls
    solver: dict[str, Any] = field(default_factory=dict)
    pad: PadGeometry | None = None
    warnings: list[str] = field(default_factory=list)  # for the user (e.g. a clamped gap)


def read_yaml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


@overload
def _vec(value: Any, n: Literal[2], where: str) -> tuple[float, float]: ...
@overload
def _vec(value: Any, n: Literal[3], where: str) -> tuple[float, float, float]: ...
def _vec(value: Any, n: int, where: str) -> tuple[float, ...]:
    """``value`` as ``n`` floats (a point or extent of the geometry file)."""
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected {n} numbers, found {value!r}") from None
    if len(out) != n:
        raise ConfigError(f"{where}: expected {n} numbers, found {len(out)}")
    return out


def _req(d: dict, key: str, where: str) -> Any:
    if not isinstance(d, dict) or key not in d:
        raise ConfigError(f"{where}: missing key {key!r}")
    return d[key]


def _material(name: str, spec: Any, base: Path, where: str) -> Material:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: expected a mapping")
    kind = spec.get("kind", "air")
    if kind == "nonlinear":
        csv = Path(str(_req(spec, "bh_csv", where)))
        path = csv if csv.is_absolute() else base / csv
        if not path.is_file():
            path = data_path(csv.name)
        return Material(name, "nonlinear", bh=BHCurve.from_csv(path))
    return Material(name, kind, mu_r=float(spec.get("mu_r", 1.0)))


def _controls(spec: Any, where: str, default: MeshControls) -> MeshControls:
    if spec is None:
        return default
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: expected a mapping")
    known = {f.name for f in fields(MeshControls)}
    bad = sorted(set(spec) - known)
    if bad:
        raise ConfigError(f"{where}: unknown keys {bad}; known: {sorted(known)}")
    try:
        values: dict[str, Any] = {k: float(v) if k != "min_cells_per_interval" else int(v)
                                  for k, v in spec.items() if k != "refine"}
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if "refine" in spec:
        values["refine"] = refine_regions(spec["refine"], f"{where}.refine")
    return checked_controls(replace(default, **values), where)


def refine_regions(spec: Any, where: str) -> tuple[RefineRegion, ...]:
    """The ``mesh.refine`` list of a geometry file: ``[{lo: [x, y, z], hi: [x, y, z],
    levels: 1}, ...]`` [m] (ConfigError naming ``where``)."""
    if spec is None:
        return ()
    if not isinstance(spec, list):
        raise ConfigError(f"{where}: expected a list of {{lo, hi, levels}} boxes")
    out = []
    for k, r in enumerate(spec):
        w = f"{where}[{k}]"
        if not isinstance(r, dict):
            raise ConfigError(f"{w}: expected a mapping with lo, hi and levels")
        bad = sorted(set(r) - {"lo", "hi", "levels"})
        if bad:
            raise ConfigError(f"{w}: unknown keys {bad}; known: ['hi', 'levels', 'lo']")
        levels = r.get("levels", 1)
        if isinstance(levels, bool) or not isinstance(levels, int):
            raise ConfigError(f"{w}.levels: expected an integer, found {levels!r}")
        lo = _vec(_req(r, "lo", w), 3, w + ".lo")
        hi = _vec(_req(r, "hi", w), 3, w + ".hi")
        try:
            out.append(RefineRegion(lo, hi, levels))
        except ConfigError as exc:
            raise ConfigError(f"{w}: {exc}") from None
    return tuple(out)


def checked_controls(controls: MeshControls, where: str) -> MeshControls:
    """``controls`` after the checks MeshControls leaves to its readers (ConfigError naming
    ``where``)."""
    if controls.min_cells_per_interval < 1:
        raise ConfigError(f"{where}: expected min_cells_per_interval >= 1, found "
                          f"{controls.min_cells_per_interval}")
    if not 0 < controls.memory_fraction <= 1:
        raise ConfigError(f"{where}: expected 0 < memory_fraction <= 1, found "
                          f"{controls.memory_fraction}")
    return controls


def load_geometry_file(path: str | Path) -> GeometryFile:
    path = Path(path)
    data = read_yaml(path)
    solver = dict(data.get("solver") or {})
    if "pad" in data:
        spec = dict(data["pad"] or {})
        gap = float(spec.pop("gap_m", 0.001))
        current = float(spec.pop("current_A", 0.0))
        pad = PadGeometry.from_dict(spec, where=f"{path}: pad")
        note = gap_warning(pad, gap)
        return GeometryFile(pad_geometry(pad, gap, current),
                            _controls(data.get("mesh"), f"{path}: mesh", pad.mesh_controls()),
                            solver, pad, [f"{path}: {note}"] if note else [])
    base = path.parent
    mats = {n: _material(n, s, base, f"{path}: materials.{n}")
            for n, s in (data.get("materials") or {}).items()}
    boxes = [Box(str(_req(b, "name", f"{path}: boxes[{k}]")),
                 _vec(_req(b, "lo", f"{path}: boxes[{k}]"), 3, f"{path}: boxes[{k}].lo"),
                 _vec(_req(b, "hi", f"{path}: boxes[{k}]"), 3, f"{path}: boxes[{k}].hi"),
                 str(b.get("material", "air"))) for k, b in enumerate(data.get("boxes") or [])]
    coils = []
    for k, c in enumerate(data.get("coils") or []):
        w = f"{path}: coils[{k}]"
        inner, outer = _req(c, "inner", w), _req(c, "outer", w)
        coils.append(Coil(str(_req(c, "name", w)), axis_index(_req(c, "axis", w), w + ".axis"),
                          (_vec(inner[0], 2, w), _vec(inner[1], 2, w)),
                          (_vec(outer[0], 2, w), _vec(outer[1], 2, w)),
                          _vec(_req(c, "extent", w), 2, w + ".extent"),
                          float(_req(c, "turns", w)), float(c.get("current_A", 0.0)),
                          c.get("body")))
    bodies = []
    for k, b in enumerate(data.get("bodies") or []):
        w = f"{path}: bodies[{k}]"
        enc = b.get("enclosure")
        ref = b.get("reference_point_m")
        bodies.append(Body(str(_req(b, "name", w)), tuple(_req(b, "boxes", w)),
                           None if enc is None else
                           (_vec(_req(enc, "lo", w + ".enclosure"), 3, w + ".enclosure.lo"),
                            _vec(_req(enc, "hi", w + ".enclosure"), 3, w + ".enclosure.hi")),
                           None if ref is None else _vec(ref, 3, w + ".reference_point_m")))
    dom = _req(data, "domain", str(path))
    sym = [SymmetryPlane(axis_index(_req(s, "axis", f"{path}: symmetry"), f"{path}: symmetry"),
                         float(s.get("value", 0.0)), s.get("kind"))
           for s in (data.get("symmetry") or [])]
    geo = Geometry(mats, boxes, coils, bodies,
                   (_vec(_req(dom, "lo", f"{path}: domain"), 3, f"{path}: domain.lo"),
                    _vec(_req(dom, "hi", f"{path}: domain"), 3, f"{path}: domain.hi")),
                   sym, name=str(data.get("name", path.stem)))
    return GeometryFile(geo, _controls(data.get("mesh"), f"{path}: mesh", MeshControls()),
                        solver)


def pad_from_rig_file(path: str | Path) -> PadGeometry:
    """PadGeometry from a rig YAML, validated as a rig configuration (every key optional):
    ``pads.defaults.turns``, ``electromagnetic.magnetic_circuit.{pole_length_m, pole_width_m,
    pole_offset_m}`` and ``electromagnetic.fem.pad`` (PadGeometry keys, which win).
    A file with a top-level ``pad`` mapping (a parametric geometry file) is accepted too."""
    data = read_yaml(path)
    if isinstance(data.get("pad"), dict):
        return pad_from_rig_dict(data, str(path))
    from ..config import load_config
    return pad_from_config(load_config(path))


def pad_from_config(cfg: Any) -> PadGeometry:
    """PadGeometry of a validated rig configuration (:class:`magbrake_sim.config.RigConfig`)."""
    return pad_from_rig_dict(cfg.model_dump(), str(cfg.source or "<configuration>"))


def pad_from_rig_dict(data: dict[str, Any], path: str = "<configuration>") -> PadGeometry:
    """:func:`pad_from_rig_file` for a configuration already read (e.g. a RigConfig dump)."""
    if "pad" in data and isinstance(data["pad"], dict):
        spec = {k: v for k, v in data["pad"].items() if k not in ("gap_m", "current_A")}
        return PadGeometry.from_dict(spec, where=f"{path}: pad")
    values: dict[str, Any] = {}
    try:
        turns = data.get("pads", {}).get("defaults", {}).get("turns")
        mc = data.get("electromagnetic", {}).get("magnetic_circuit", {}) or {}
        fem = data.get("electromagnetic", {}).get("fem", {}) or {}
    except AttributeError:
        raise ConfigError(f"{path}: expected mappings under pads and electromagnetic") from None
    if turns is not None:
        values["turns"] = float(turns)
    if "pole_length_m" in mc:
        values["pad_length_m"] = float(mc["pole_length_m"])
    if "pole_width_m" in mc:
        values["pole_width_m"] = float(mc["pole_width_m"])
        if "pole_offset_m" in mc:
            # rounded so that equal geometries hash equal (cache keys)
            values["slot_width_m"] = round(
                2 * (float(mc["pole_offset_m"]) - values["pole_width_m"] / 2), 9)
    # null (or absent) keeps the default, as in the schema (config.FemPadConfig)
    values.update({k: v for k, v in (fem.get("pad") or {}).items() if v is not None})
    return PadGeometry.from_dict(values, where=f"{path}: electromagnetic.fem.pad")
