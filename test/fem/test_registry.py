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


def test_default_rig_uses_the_shipped_flux_maps():
    """The default configuration's model is ``flux_map`` and its pad's maps ship with the
    package (cache key of geometry, materials, mesh controls and grid), so the README demo
    computes nothing: a change of config/default.yaml's pad must come with new maps."""
    from magbrake_sim.fem.models import _pad_of
    from magbrake_sim.fem.tables import DEFAULT_GRID, FluxForceMap, shipped_path, table_key

    cfg = load_config(None)
    assert cfg.electromagnetic.model == "flux_map"
    key = table_key(_pad_of(cfg), DEFAULT_GRID)
    path = shipped_path(key)
    assert path.is_file(), f"no shipped maps for the default pad (key {key})"
    fmap = FluxForceMap.load(path)
    assert fmap.meta["key"] == key and fmap.meta["pad"] == _pad_of(cfg).to_dict()
    model = create_model("flux_map", cfg.with_changes(**{"pads.count": 1}))
    assert model.describe()["key"] == key
