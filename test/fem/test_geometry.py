"""Geometry validation and mesh construction: clear errors, meshes that follow every face."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from magbrake_sim.errors import ConfigError
from magbrake_sim.fem import Box, MeshControls, PadGeometry, build_mesh, pad_geometry
from magbrake_sim.fem.mesh import grade_axis


def test_overlapping_boxes_of_different_materials_are_refused() -> None:
    geo = pad_geometry(PadGeometry(), 0.002)
    geo.boxes.append(Box("intruder", (-0.01, -0.01, -0.01), (0.01, 0.001, 0.01), "pad_steel"))
    with pytest.raises(ConfigError, match="intruder.*overlap|overlap"):
        geo.validate()


def test_coil_crossing_iron_is_refused() -> None:
    geo = pad_geometry(PadGeometry(), 0.002)
    coil = geo.coils[0]
    (u0, v0), (u1, v1) = coil.inner
    # shrink the winding's hole so that it cuts through the yoke
    geo.coils[0] = replace(coil, inner=((u0 + 0.02, v0 + 0.01), (u1 - 0.02, v1 - 0.01)))
    with pytest.raises(ConfigError, match="crosses magnetic box"):
        geo.validate()


def test_body_not_enclosed_by_air_is_refused() -> None:
    geo = pad_geometry(PadGeometry(), 0.002)
    body = geo.bodies[0]
    lo, hi = body.enclosure
    geo.bodies[0] = replace(body, enclosure=((lo[0], -0.01, lo[2]), hi))  # into the rail
    with pytest.raises(ConfigError, match="not enclosed by air"):
        geo.validate()


def test_mesh_too_large_is_refused_before_building() -> None:
    geo = pad_geometry(PadGeometry(), 0.002)
    with pytest.raises(ConfigError, match="GiB"):
        build_mesh(geo, MeshControls())  # Table 1's sizes everywhere: far too many cells


def test_grading_contains_faces_and_respects_sizes() -> None:
    c = MeshControls(min_size_m=0.001, max_size_m=0.02, growth_rate=1.3)
    x = grade_axis(-0.2, 0.2, [-0.05, 0.0, 0.0123, 0.05], [-0.05, 0.05], c)
    for face in (-0.2, -0.05, 0.0, 0.0123, 0.05, 0.2):
        assert np.min(np.abs(x - face)) < 1e-12
    h = np.diff(x)
    assert h.min() > 0 and h.max() <= 0.02 * 1.05
    ratio = h[1:] / h[:-1]
    # growth limited except where an interval boundary forces a cut
    assert np.quantile(np.maximum(ratio, 1 / ratio), 0.9) <= 1.3 * 1.15


def test_quarter_mesh_materials_and_boundaries() -> None:
    p = PadGeometry()
    mesh = build_mesh(pad_geometry(p, 0.002), p.mesh_controls())
    assert mesh.coords[0][0] == 0.0 and mesh.coords[2][0] == 0.0
    geo = pad_geometry(p, 0.002)
    iron = mesh.cell_material == mesh.materials.index("pad_steel")
    # the mesh follows every face: the iron cells' volume is exactly a quarter of the pad's
    h = [np.diff(c) for c in mesh.coords]
    vol = (h[0][None, None, :] * h[1][None, :, None] * h[2][:, None, None]).ravel()
    pad_volume = sum(geo.box(n).volume_m3() for n in ("pole_neg", "pole_pos", "yoke"))
    assert vol[iron].sum() == pytest.approx(pad_volume / 4, rel=1e-12)
    # far boundary tangential edges are fixed, the natural z = 0 plane's are not
    assert mesh.dirichlet_edges.any()
    nx, ny, nz = mesh.shape
    on_z0 = mesh.edge_id(0, np.arange(nx), ny // 2, 0)
    assert not mesh.dirichlet_edges[on_z0].any()
    on_x0 = mesh.edge_id(2, 0, ny // 2, np.arange(nz))
    assert mesh.dirichlet_edges[on_x0].all()
