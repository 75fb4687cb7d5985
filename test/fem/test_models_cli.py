"""The EM models built on the FEM, and the command line."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from magbrake_sim.cli import main
from magbrake_sim.fem import (
    MagnetostaticProblem,
    PadGeometry,
    air_gap_m,
    maxwell_force,
    pad_geometry,
)
from magbrake_sim.fem.models import FemModel, FluxMapModel
from magbrake_sim.fem.tables import TableGrid, compute_map, fit_alpha

REPO = Path(__file__).resolve().parents[2]
SPLINE_FORCE_RTOL = 0.06  # ∂W'/∂y of the co-energy spline vs Maxwell stress at the nodes
SPLINE_FLUX_RTOL = 0.03  # ∂W'/∂i of the spline vs the FEM flux linkage at the nodes


@pytest.fixture(scope="module")
def small_map(coarse):
    pad = PadGeometry(**coarse)
    grid = TableGrid(gaps_m=(0.0015, 0.002, 0.003, 0.004), currents_A=(0.0, 5.0, 10.0))
    return pad, compute_map(pad, grid, progress=None)


def test_flux_map_is_energy_consistent_and_matches_fem(small_map) -> None:
    pad, fmap = small_map
    model = FluxMapModel(3, pad, fmap=fmap)
    y = np.array([0.002, 0.003, 0.0025])
    pose = np.zeros((3, 6))
    pose[:, 1] = y
    i = np.array([5.0, 10.0, 7.5])  # the third pad between the grid nodes
    st = model.evaluate(i, pose)
    # against the FEM at the grid nodes (spline derivative vs direct quantities)
    for k in range(2):
        a = list(fmap.current_A).index(i[k])
        b = list(fmap.gap_m).index(y[k])
        assert st.flux_linkage_Wb[k] == pytest.approx(fmap.flux_linkage_Wb[a, b],
                                                      rel=SPLINE_FLUX_RTOL)
        assert st.force_N[k, 1] == pytest.approx(fmap.force_y_N[a, b], rel=SPLINE_FORCE_RTOL)
    # reciprocity of the interpolant: ∂ψ/∂y = ∂F/∂i (finite difference in current)
    di = 1e-4
    up = model.evaluate(i + di, pose).force_N[:, 1]
    dn = model.evaluate(i - di, pose).force_N[:, 1]
    inner = [0, 2]  # pad 2 sits at the grid's largest current, where the model clips
    np.testing.assert_allclose(st.dflux_dpose[inner, 1], ((up - dn) / (2 * di))[inner],
                               rtol=1e-5)
    np.testing.assert_allclose(st.energy_J + st.coenergy_J, i * st.flux_linkage_Wb, rtol=1e-12)


def test_alpha_fit_recovers_eq15() -> None:
    y = np.linspace(0, 0.35, 30)
    L = 0.01 * 0.2 / (0.2 + 0.35 * (y / 0.35) ** 3.5)
    fit = fit_alpha(y, L)
    assert fit["alpha"] == pytest.approx(3.5, rel=1e-4)
    assert fit["l_m"] == pytest.approx(0.2, rel=1e-4)
    assert fit["rms_relative_residual"] < 1e-6


def test_fem_model_reuses_identical_pads_and_matches_direct_solve(coarse) -> None:
    pad = PadGeometry(**coarse)
    model = FemModel(3, pad)
    pose = np.zeros((3, 6))
    pose[:, 1] = [0.002, 0.002, 0.0021]
    st = model.evaluate(np.array([8.0, 8.0, 8.0]), pose)
    assert st.stats["unique_solves"] == 2
    assert st.flux_linkage_Wb[0] == st.flux_linkage_Wb[1]
    # the models solve the mechanics' gap y at the air gap y + contact_gap_m
    direct = MagnetostaticProblem(pad_geometry(pad, air_gap_m(pad, 0.0021)),
                                  pad.mesh_controls()).solve({"winding": 8.0})
    # pad 3 used the deformed 2 mm mesh: remeshing at 2.1 mm changes results by mesh error only
    assert st.flux_linkage_Wb[2] == pytest.approx(direct.flux_linkage_Wb("winding"), rel=0.01)
    assert st.force_N[2, 1] == pytest.approx(maxwell_force(direct, "pad").force_N[1], rel=0.03)
    assert st.dflux_dpose[0, 1] < 0  # opening the gap lowers the flux
    # a warm, chord-started second call gives the same answer
    again = model.evaluate(np.array([8.0, 8.0, 8.0]), pose)
    np.testing.assert_allclose(again.flux_linkage_Wb, st.flux_linkage_Wb, rtol=1e-5)


def test_cli_solve_json(capsys) -> None:
    code = main(["fem", "solve", str(REPO / "config/fem/c_core.yaml"), "--current", "4",
                 "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"bodies", "coils", "dofs", "newton_iterations", "solve_time_s"}
    magnet, bar = out["bodies"]["magnet"]["force_N"], out["bodies"]["bar"]["force_N"]
    assert magnet[1] < 0 and bar[1] == pytest.approx(-magnet[1], rel=2e-3)
    assert out["coils"]["winding"]["flux_linkage_Wb"] > 0


def test_cli_reports_bad_geometry(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text((REPO / "config/fem/c_core.yaml").read_text().replace(
        "material: bar_iron}", "material: iron}\n  - {name: x, lo: [-0.01, -0.01, -0.01], "
        "hi: [0.01, 0.01, 0.01], material: bar_iron}", 1))
    assert main(["fem", "solve", str(bad)]) == 1
    assert "overlap" in capsys.readouterr().err


def test_fem_model_reciprocity_matches_difference_of_flux(coarse) -> None:
    """∂ψ/∂y from the linearised stress along ∂A/∂i equals a difference of ψ in the gap."""
    pad = PadGeometry(**coarse)
    pose = np.zeros((1, 6))
    pose[0, 1] = 0.002
    recip = FemModel(1, pad).evaluate(np.array([12.0]), pose)
    diff = FemModel(1, pad, pose_derivatives="difference").evaluate(np.array([12.0]), pose)
    assert recip.dflux_dpose[0, 1] == pytest.approx(diff.dflux_dpose[0, 1], rel=0.02)
    assert abs(recip.dflux_dpose[0, 0]) < 1e-6 * abs(recip.dflux_dpose[0, 1])


def _read_legacy_vtk(path: Path) -> dict:
    """The points, cells, cell types and cell data of a legacy ASCII VTK unstructured grid."""
    lines = path.read_text().split("\n")
    assert lines[0].startswith("# vtk DataFile Version") and lines[2] == "ASCII"
    assert lines[3] == "DATASET UNSTRUCTURED_GRID"
    out: dict = {"fields": {}}
    k = 4

    def block(rows: int, dtype=float) -> np.ndarray:
        nonlocal k
        data = np.array([line.split() for line in lines[k:k + rows]], dtype=dtype)
        k += rows
        return data

    while k < len(lines):
        words = lines[k].split()
        k += 1
        if not words:
            continue
        if words[0] == "POINTS":
            out["points"] = block(int(words[1]))
        elif words[0] == "CELLS":
            out["cells"] = block(int(words[1]), int)
        elif words[0] == "CELL_TYPES":
            out["types"] = block(int(words[1]), int).ravel()
        elif words[0] == "CELL_DATA":
            out["n_cell_data"] = int(words[1])
        elif words[0] == "VECTORS":
            out["fields"][words[1]] = block(out["n_cell_data"])
        elif words[0] == "SCALARS":
            assert lines[k] == "LOOKUP_TABLE default"
            k += 1
            out["fields"][words[1]] = block(out["n_cell_data"]).ravel()
    return out


def test_cli_exports_the_fields_as_vtk_and_png(tmp_path, capsys) -> None:
    """``fem solve --vtk --png``: the VTK file holds the solved mesh (hexahedra with positive
    volume, every node used) and its cell fields, equal to the solution's; the PNG is one."""
    import matplotlib.image

    from magbrake_sim.fem.export import cell_fields
    from magbrake_sim.fem.io import load_geometry_file

    geometry = REPO / "config/fem/c_core.yaml"
    vtk, png = tmp_path / "fields.vtk", tmp_path / "fields.png"
    assert main(["fem", "solve", str(geometry), "--current", "4", "--json", "--vtk", str(vtk),
                 "--png", str(png)]) == 0
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert f"wrote {vtk}" in captured.err and f"wrote {png}" in captured.err
    grid = _read_legacy_vtk(vtk)
    cells = grid["cells"]
    assert cells.shape == (summary["cells"], 9) and np.all(cells[:, 0] == 8)
    assert np.all(grid["types"] == 12)  # VTK_HEXAHEDRON
    corners = grid["points"][cells[:, 1:]]  # (cells, 8, 3) in VTK's order
    # VTK's order: 0-1-2-3 the bottom face counter-clockwise, 4-7 above them.
    along, across, up = (corners[:, k] - corners[:, 0] for k in (1, 3, 4))
    assert np.all(np.einsum("ij,ij->i", np.cross(along, across), up) > 0)
    assert np.array_equal(np.unique(cells[:, 1:]), np.arange(len(grid["points"])))
    spec = load_geometry_file(geometry)
    geo = spec.geometry.with_currents({c.name: 4.0 for c in spec.geometry.coils})
    prob = MagnetostaticProblem(geo, spec.controls)
    expected = cell_fields(prob.solve())
    np.testing.assert_allclose(grid["points"], prob.mesh.nodes, rtol=1e-8, atol=1e-12)
    assert set(grid["fields"]) == set(expected)
    for name, values in expected.items():
        scale = np.abs(values).max()
        np.testing.assert_allclose(grid["fields"][name], values, rtol=1e-7, atol=1e-8 * scale)
    assert grid["fields"]["B_magnitude_T"].max() > 0.1  # 400 ampere-turns across 4 mm of air
    image = matplotlib.image.imread(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and image.shape[:2] == (780, 910)
    assert image[..., :3].std() > 0.1  # a picture, not a blank canvas


def _no_compute(*args, **kwargs):
    raise AssertionError("the maps were computed instead of read")


def test_fem_table_writes_the_tables_of_the_shipped_maps(tmp_path, monkeypatch, capsys) -> None:
    """``fem table --config config/default.yaml``: the default pad's maps ship with the
    package, so nothing is computed; the four files hold those maps."""
    from magbrake_sim.fem import tables

    monkeypatch.setenv("MAGBRAKE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(tables, "compute_map", _no_compute)
    out = tmp_path / "tables"
    assert main(["fem", "table", "--config", str(REPO / "config/default.yaml"),
                 "--out", str(out)]) == 0
    captured = capsys.readouterr()
    written = tables.FluxForceMap.load(out / "flux_force_map.npz")
    key = written.meta["key"]
    shipped = tables.FluxForceMap.load(tables.shipped_path(key))
    assert f"using cached {tables.shipped_path(key)}" in captured.err
    for name in ("current_A", "gap_m", "flux_linkage_Wb", "force_y_N", "coenergy_J"):
        np.testing.assert_array_equal(getattr(written, name), getattr(shipped, name))
    k = int(np.flatnonzero(shipped.current_A == tables.DEFAULT_GRID.reference_current_A)[0])
    table = np.loadtxt(out / "inductance_table.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 0], shipped.gap_m, rtol=1e-8)
    np.testing.assert_allclose(table[:, 1], shipped.flux_linkage_Wb[k] / shipped.current_A[k],
                               rtol=1e-8)
    rows = np.loadtxt(out / "flux_force_map.csv", delimiter=",", skiprows=1)
    assert rows.shape == (shipped.current_A.size * shipped.gap_m.size, 5)
    np.testing.assert_allclose(rows[:, 3].reshape(shipped.force_y_N.shape), shipped.force_y_N,
                               rtol=1e-8)
    fit = json.loads((out / "alpha_fit.json").read_text())
    assert f"alpha = {fit['alpha']:.3f}" in captured.out
    assert not (tmp_path / "cache").exists()  # nothing computed, nothing cached


def test_fem_table_rejects_a_misspelt_pad_key(tmp_path, capsys) -> None:
    rig = tmp_path / "rig.yaml"
    rig.write_text("electromagnetic: {fem: {pad: {pole_heigth_m: 0.05}}}\n")
    assert main(["fem", "table", "--config", str(rig), "--out", str(tmp_path / "t")]) == 1
    assert "electromagnetic.fem.pad.pole_heigth_m: unknown key; did you mean 'pole_height_m'?" \
        in capsys.readouterr().err


def test_cached_map_computes_once_per_pad_and_grid(tmp_path, monkeypatch) -> None:
    """A map is computed on first use, saved under its key in $MAGBRAKE_CACHE/fem and read
    from there afterwards; another pad or grid is another key, hence another computation."""
    from magbrake_sim.fem import tables

    calls = []

    def compute(pad, grid, progress=None, **engine):
        calls.append(tables.table_key(pad, grid))
        i, y = np.array(grid.currents_A), np.array(grid.gaps_m)
        psi = np.outer(i, 1.0 / (1.0 + 100.0 * y))
        return tables.FluxForceMap(i, y, psi, -psi ** 2, 0.5 * psi * i[:, None], psi,
                                   {"key": calls[-1]})

    monkeypatch.setenv("MAGBRAKE_CACHE", str(tmp_path))
    monkeypatch.setattr(tables, "compute_map", compute)
    pad = PadGeometry(contact_gap_m=3e-4)  # no shipped maps for this pad
    grid = TableGrid(gaps_m=(0.0, 0.001, 0.01), currents_A=(0.0, 5.0, 10.0))
    first = tables.cached_map(pad, grid, progress=None)
    key = tables.table_key(pad, grid)
    assert calls == [key] and (tmp_path / "fem" / f"flux_map_{key}.npz").is_file()
    monkeypatch.setattr(tables, "compute_map", _no_compute)
    again = tables.cached_map(pad, grid, progress=None)
    np.testing.assert_array_equal(again.flux_linkage_Wb, first.flux_linkage_Wb)
    assert again.meta == first.meta
    monkeypatch.setattr(tables, "compute_map", compute)
    tables.cached_map(pad.replace(contact_gap_m=2e-4), grid, progress=None)
    tables.cached_map(pad, TableGrid(grid.gaps_m, grid.currents_A, 4.0), progress=None)
    assert len(calls) == 3 and len(set(calls)) == 3
