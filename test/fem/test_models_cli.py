"""The EM models built on the FEM, and the command line."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from magbrake_sim.cli import main
from magbrake_sim.fem import (MagnetostaticProblem, PadGeometry, air_gap_m, maxwell_force,
                              pad_geometry)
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
