"""The test sequence's phases as a run goes through them (magbrake_sim.sequence)."""
import numpy as np
import pytest

from magbrake_sim import simulate

STEADY_TOLERANCE = 1e-3  # relative: the contact phase ends once |dI/dt| / I < 0.02 / s


@pytest.mark.parametrize("method", ["stiff", "compiled"])
def test_zero_detachments_runs_the_contact_phase_only(default_cfg, method):
    """``sequence.detachments: 0``: the winding is energised until the current is steady, then
    the test ends; no pad is pulled."""
    cfg = default_cfg.with_changes(**{"pads.count": 2, "sequence.detachments": 0,
                                      "electromagnetic.model": "magnetic_circuit",
                                      "pads.defaults.thermal.enabled": False})
    result = simulate(cfg, method=method)
    s, ts = result.summary, result.timeseries
    assert [p["phase"] for p in s["phases"]] == ["contact", "done"]
    assert s["detachments"] == [] and s["pad_detachments"] == []
    assert s["steady_current_A"] == pytest.approx(s["steady_current_expected_A"],
                                                  rel=STEADY_TOLERANCE)
    assert s["sim_time_s"] == pytest.approx(s["phases"][1]["t_s"])
    assert s["sim_time_s"] < cfg.sequence.contact_max_s  # ended by the steady current
    for k in (1, 2):
        assert np.all(ts[f"pad{k}_load_cell_N"] == 0.0)  # never pulled
        assert ts[f"pad{k}_gap_m"].max() < 1e-5  # still on the rail


def test_disabled_sequence_runs_nothing(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 1, "sequence.enabled": False,
                                      "electromagnetic.model": "lumped"})
    s = simulate(cfg, duration_s=0.01).summary
    assert [p["phase"] for p in s["phases"]] == ["done"]
    assert s["detachments"] == [] and s["peak_load_cell_N"] == 0.0
