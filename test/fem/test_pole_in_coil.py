"""A body inside another body's coil: a centre pole in a fixed coil, in an iron frame
(test/fem/data/pole_in_coil.yaml). Its force through the command line, against a refined mesh
and against virtual work."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from magbrake_sim.cli import main
from magbrake_sim.errors import ConfigError
from magbrake_sim.fem.io import load_geometry_file

GEOMETRY = Path(__file__).resolve().parent / "data" / "pole_in_coil.yaml"
FORCE_METHODS_RTOL = 0.02  # virtual work vs Maxwell stress, and coarse vs refined mesh
REFINED_MIN_SIZE_M = 0.001  # half the file's smallest cell


def _solve_json(capsys, *extra: str) -> dict:
    assert main(["fem", "solve", str(GEOMETRY), "--current", "5", "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_enclosure_may_lie_in_another_coils_hole_but_not_reach_its_winding() -> None:
    geo = load_geometry_file(GEOMETRY).geometry
    geo.validate()
    pole = geo.bodies[0]
    elo, ehi = geo.enclosure(pole)  # derived: the file gives none
    coil = geo.coils[0]
    (iu0, iv0), (iu1, iv1) = coil.inner  # (z, x) of the hole; the pole is longer than the coil
    assert iu0 < elo[2] < ehi[2] < iu1 and iv0 < elo[0] < ehi[0] < iv1
    assert elo[1] < coil.extent[0] < coil.extent[1] < ehi[1]
    wide = replace(pole, enclosure=((-0.015, elo[1], -0.015), (0.015, ehi[1], 0.015)))
    geo.bodies[0] = wide
    with pytest.raises(ConfigError, match="winding of coil coil"):
        geo.validate()


def test_pole_force_from_the_cli_agrees_with_virtual_work_and_a_refined_mesh(capsys) -> None:
    out = _solve_json(capsys, "--force-method", "both")
    pole = out["bodies"]["pole"]
    mst = pole["by_method"]["mst"]["force_N"]
    vw = pole["by_method"]["virtual-work"]["force_N"]
    assert mst[1] < 0  # pulled towards the nearer (bottom) plate
    assert abs(mst[0]) < 1e-9 * abs(mst[1]) and abs(mst[2]) < 1e-9 * abs(mst[1])
    assert vw[1] == pytest.approx(mst[1], rel=FORCE_METHODS_RTOL)
    assert pole["relative_difference"] < FORCE_METHODS_RTOL
    fine = _solve_json(capsys, "--min-size-m", str(REFINED_MIN_SIZE_M))
    assert fine["dofs"] > 2 * out["dofs"]
    assert fine["bodies"]["pole"]["force_N"][1] == pytest.approx(mst[1], rel=FORCE_METHODS_RTOL)
