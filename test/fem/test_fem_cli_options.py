"""`magbrake fem solve` options: --mesh-only, mesh settings, timings, the pad gap warning, the
memory refusal, and the default force enclosure."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from magbrake_sim.cli import main
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, pad_geometry
from magbrake_sim.fem.io import load_geometry_file
from magbrake_sim.fem.post import maxwell_force

REPO = Path(__file__).resolve().parents[2]
C_CORE = REPO / "config" / "fem" / "c_core.yaml"
POLE_IN_COIL = Path(__file__).resolve().parent / "data" / "pole_in_coil.yaml"
DEFAULT_ENCLOSURE_RTOL = 0.02  # MST on the derived enclosure vs the pad's own enclosure


def test_mesh_only_prints_the_mesh_without_solving(capsys) -> None:
    assert main(["fem", "solve", str(C_CORE), "--mesh-only", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    spec = load_geometry_file(C_CORE)
    prob = MagnetostaticProblem(spec.geometry, spec.controls)
    assert (out["cells"], out["dofs"]) == (prob.mesh.n_cells, prob.dofs)
    assert 0 < out["memory_estimate_bytes"] < out["memory_allowed_bytes"]
    assert out["memory_fraction"] == spec.controls.memory_fraction
    assert "bodies" not in out
    assert main(["fem", "solve", str(C_CORE), "--mesh-only"]) == 0
    text = capsys.readouterr().out
    assert f"{prob.mesh.n_cells} cells" in text and f"{prob.dofs} DOFs" in text
    assert "memory estimate" in text and "fits" in text


def test_mesh_settings_on_the_command_line(capsys) -> None:
    def cells(*extra: str) -> int:
        assert main(["fem", "solve", str(C_CORE), "--mesh-only", "--json", *extra]) == 0
        return json.loads(capsys.readouterr().out)["cells"]

    base = cells()
    assert cells("--min-size-m", "0.002") > base
    assert cells("--min-cells-per-interval", "3") > base
    assert cells("--subdivide", "2") == 8 * base
    assert main(["fem", "solve", str(C_CORE), "--mesh-only", "--min-cells-per-interval",
                 "0"]) == 1
    assert "min_cells_per_interval >= 1" in capsys.readouterr().err
    assert main(["fem", "solve", str(C_CORE), "--mesh-only", "--min-size-m", "0.5"]) == 1
    assert "min_size_m <= max_size_m" in capsys.readouterr().err


def test_memory_refusal_names_memory_fraction(capsys) -> None:
    assert main(["fem", "solve", str(C_CORE), "--memory-fraction", "1e-6"]) == 1
    err = capsys.readouterr().err
    assert "memory_fraction" in err and "Traceback" not in err


def test_pad_gap_below_the_contact_gap_is_warned_about(tmp_path, capsys) -> None:
    path = tmp_path / "pad.yaml"
    path.write_text("pad: {gap_m: 0.00005, current_A: 5}\n")
    assert main(["fem", "solve", str(path), "--mesh-only"]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "below contact_gap_m" in err and str(path) in err
    path.write_text("pad: {gap_m: 0.0002, current_A: 5}\n")
    assert main(["fem", "solve", str(path), "--mesh-only"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_solve_reports_field_and_inductance_times_apart(capsys) -> None:
    assert main(["fem", "solve", str(POLE_IN_COIL), "--json", "--min-size-m", "0.004",
                 "--force-method", "volume"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["solve_time_s"] > 0 and out["inductance_time_s"] > 0
    assert out["bodies"]["pole"]["force_method"] == "volume"
    assert out["bodies"]["pole"]["force_N"][1] < 0


def test_default_enclosure_lies_in_the_air_around_the_body(coarse) -> None:
    pad = PadGeometry(**coarse, pad_mu_r=1000.0, rail_mu_r=500.0)  # linear: one solve
    geo = pad_geometry(pad, 0.002)
    given = maxwell_force(MagnetostaticProblem(geo, pad.mesh_controls()).solve(
        {"winding": 10.0}), "pad").force_N[1]
    geo.bodies = [replace(b, enclosure=None) for b in geo.bodies]
    geo.validate()
    elo, ehi = geo.enclosure(geo.bodies[0])
    assert 0.0 < elo[1] < 0.002  # in the air gap, between rail head and pole faces
    blo, bhi = geo.body_bounds(geo.bodies[0])
    assert np.all(elo < blo) and np.all(ehi > bhi)
    derived = maxwell_force(MagnetostaticProblem(geo, pad.mesh_controls()).solve(
        {"winding": 10.0}), "pad").force_N[1]
    assert derived == pytest.approx(given, rel=DEFAULT_ENCLOSURE_RTOL)
