"""The complete model's EM models are reachable by name from a rig configuration."""
import numpy as np
import pytest

from magbrake_sim import load_config, simulate
from magbrake_sim.em import create_model


def test_flux_map_from_the_default_rig_runs_the_detachment_test():
    cfg = load_config(None).with_changes(**{"pads.count": 2, "sequence.detachments": 1,
                                            "pads.defaults.thermal.enabled": False})
    result = simulate(cfg, model="flux_map")
    s = result.summary
    assert s["model"] == "flux_map"
    assert s["steady_current_A"] == pytest.approx(s["steady_current_expected_A"], rel=1e-4)
    # The FEM pad holds kilonewtons at contact and the current rises at detachment.
    assert s["detachments"][0]["load_cell_N"] > 3000.0
    assert s["peak_current_A"] > 1.5 * s["steady_current_A"]
    e = s["energy_balance"]
    assert abs(e["residual_J"]) < 1e-3 * (abs(e["mechanical_work_J"]) + abs(e["magnetic_energy_J"]))


def test_fem_model_is_built_from_the_rig_configuration():
    cfg = load_config(None).with_changes(**{"pads.count": 3})
    model = create_model("fem", cfg)
    assert model.name == "fem" and model.pads == 3
    assert model.pad.turns == cfg.pads.defaults.turns
    flux_map = create_model("flux_map", cfg)
    pose = np.zeros((3, 6))
    pose[:, 1] = 1e-3
    state = flux_map.evaluate(np.full(3, 4.0), pose)
    assert np.all(state.force_N[:, 1] < 0)  # attracting


def test_fem_schema_has_the_pad_and_model_options():
    """``electromagnetic.fem`` (config.FemConfig) lists exactly PadGeometry's keys under
    ``pad`` and FemModel's options beside it, so no option is unreachable or unchecked."""
    import dataclasses
    import inspect

    from magbrake_sim.config import FemConfig, FemPadConfig
    from magbrake_sim.fem import PadGeometry
    from magbrake_sim.fem.models import FemModel

    assert list(FemPadConfig.model_fields) == [f.name for f in dataclasses.fields(PadGeometry)]
    options = [p for p in inspect.signature(FemModel).parameters if p not in ("pads", "pad")]
    assert sorted(set(FemConfig.model_fields) - {"pad", "mesh"}) == sorted(options)


def test_fem_options_reach_the_model():
    from magbrake_sim.fem.models import FemModel

    cfg = load_config(None).with_changes(**{
        "pads.count": 1, "electromagnetic.fem.rtol": 1e-6,
        "electromagnetic.fem.pose_derivatives": "difference",
        "electromagnetic.fem.mesh.growth_rate": 2.5,
        "electromagnetic.fem.pad.contact_gap_m": 2e-4})
    model = create_model("fem", cfg)
    assert model.rtol == 1e-6 and model.pose_derivatives == "difference"
    assert model.pad.growth_rate == 2.5 and model.pad.contact_gap_m == 2e-4
    assert model.pad.min_size_m == cfg.electromagnetic.fem.mesh.min_size_m  # in-loop mesh
    default = create_model("fem", load_config(None))
    reference = FemModel(1)
    assert (default.rtol, default.remesh_fraction, default.pose_derivatives) == (
        reference.rtol, reference.remesh_fraction, reference.pose_derivatives)


def test_default_rig_uses_the_shipped_flux_maps():
    """The default configuration's model is ``flux_map`` and its pad's maps ship with the
    package (cache key of geometry, materials, mesh controls and grid), so the README demo
    computes nothing: a change of config/default.yaml's pad must come with new maps."""
    from magbrake_sim.fem.io import pad_from_config
    from magbrake_sim.fem.tables import DEFAULT_GRID, FluxForceMap, shipped_path, table_key

    cfg = load_config(None)
    assert cfg.electromagnetic.model == "flux_map"
    key = table_key(pad_from_config(cfg), DEFAULT_GRID)
    path = shipped_path(key)
    assert path.is_file(), f"no shipped maps for the default pad (key {key})"
    fmap = FluxForceMap.load(path)
    assert fmap.meta["key"] == key and fmap.meta["pad"] == pad_from_config(cfg).to_dict()
    model = create_model("flux_map", cfg.with_changes(**{"pads.count": 1}))
    assert model.describe()["key"] == key


# The shipped map against the complete model between its rows, near contact where the force
# falls fastest: the largest errors at the points below are 4.0 % in force (4.17 A at 0.05 mm;
# 3.5 % at 0.15 mm) and 0.5 % in ψ; the tolerances leave a margin over these.
MAP_FORCE_RTOL = 0.045
MAP_FLUX_RTOL = 0.01


@pytest.mark.parametrize("gap_m", [5e-5, 1.5e-4, 2.5e-4, 4e-4])
def test_shipped_map_matches_the_complete_model_between_its_rows(gap_m):
    """Off the grid in gap (and in current: 4.17 A is the steady current per pad, 11 A the
    peak after detachment), FluxMapModel against a direct solve on the map's own mesh at the
    same air gap: spline interpolation error only."""
    from magbrake_sim.fem import MagnetostaticProblem, air_gap_m, maxwell_force, pad_geometry
    from magbrake_sim.fem.io import pad_from_config

    cfg = load_config(None).with_changes(**{"pads.count": 2})
    pad = pad_from_config(cfg)
    model = create_model("flux_map", cfg)
    pose = np.zeros((2, 6))
    pose[:, 1] = gap_m
    currents = np.array([4.17, 11.0])
    got = model.evaluate(currents, pose)
    prob = MagnetostaticProblem(pad_geometry(pad, air_gap_m(pad, gap_m)), pad.mesh_controls())
    a0 = None
    for k, i in enumerate(currents):
        sol = prob.solve({"winding": float(i)}, a0=a0)
        a0 = sol.a
        force = maxwell_force(sol, "pad").force_N[1]
        psi = sol.flux_linkage_Wb("winding")
        assert got.force_N[k, 1] == pytest.approx(force, rel=MAP_FORCE_RTOL), \
            f"{i} A, {gap_m * 1e3} mm: map {got.force_N[k, 1]:.1f} N, FEM {force:.1f} N"
        assert got.flux_linkage_Wb[k] == pytest.approx(psi, rel=MAP_FLUX_RTOL), \
            f"{i} A, {gap_m * 1e3} mm: map {got.flux_linkage_Wb[k]:.5f} Wb, FEM {psi:.5f} Wb"


# The in-loop fem model (1600 bricks) against the flux map of the maps' mesh, coupled: the
# meshes differ by 1-4 % in psi; the first samples, at currents below the maps' first row
# (1 A), differ more.
COUPLED_CURRENT_RTOL = 0.03
COUPLED_FROM_S = 1.5e-3


def test_coupled_fem_model_runs_like_its_flux_map():
    """``simulate(model="fem")`` on a short window of the current's rise (fixed steps, the
    complete model solved at every step) against the same run with the flux map."""
    cfg = load_config(None).with_changes(**{"pads.count": 2,
                                            "pads.defaults.thermal.enabled": False})
    fem = simulate(cfg, model="fem", method="fixed", duration_s=0.003)
    fmap = simulate(cfg, model="flux_map", method="fixed", duration_s=0.003)
    assert fem.summary["model"] == "fem" and fem.summary["method"] == "fixed"
    t = fem.timeseries["t_s"]
    np.testing.assert_array_equal(t, fmap.timeseries["t_s"])
    late = t >= COUPLED_FROM_S
    assert late.sum() >= 3
    np.testing.assert_allclose(fem.timeseries["ammeter_current_A"][late],
                               fmap.timeseries["ammeter_current_A"][late],
                               rtol=COUPLED_CURRENT_RTOL)
    assert np.all(np.diff(fem.timeseries["ammeter_current_A"]) > 0)  # rising
