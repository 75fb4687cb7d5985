"""Circuit: steady current, L/R time constant, modularity, per-pad overrides, series."""
import numpy as np
import pytest

from magbrake_sim import simulate
from magbrake_sim.em import create_model

STEADY_TOLERANCE = 1e-6  # relative, after > 20 time constants
RISE_TOLERANCE = 2e-4  # relative to the steady current, against the analytic exponential


def _no_sequence(cfg, **changes):
    base = {"sequence.enabled": False, "pads.defaults.thermal.enabled": False}
    base.update(changes)
    return cfg.with_changes(**base)


@pytest.mark.parametrize("pads", [1, 3, 10])
def test_steady_current_parallel(default_cfg, pads):
    cfg = _no_sequence(default_cfg, **{"pads.count": pads, "circuit.supply_resistance_ohm": 0.05})
    result = simulate(cfg, duration_s=1.5)
    expected = 24.0 / (0.05 + 0.125 + 4.5 / pads)
    assert result.timeseries["ammeter_current_A"][-1] == pytest.approx(expected, rel=STEADY_TOLERANCE)
    assert result.summary["steady_current_expected_A"] == pytest.approx(expected)


def test_steady_current_series(default_cfg):
    cfg = _no_sequence(default_cfg, **{"pads.count": 4, "circuit.topology": "series",
                                       "electromagnetic.model": "literature"})
    result = simulate(cfg, duration_s=0.5)
    assert result.timeseries["ammeter_current_A"][-1] == pytest.approx(
        24.0 / (0.125 + 4 * 4.5), rel=STEADY_TOLERANCE)
    # Every pad carries the ammeter current.
    for k in range(1, 5):
        np.testing.assert_allclose(result.timeseries[f"pad{k}_current_A"],
                                   result.timeseries["ammeter_current_A"], rtol=1e-12)


@pytest.mark.parametrize("pads", [1, 10])
def test_current_rise_follows_time_constant(default_cfg, pads):
    """Literature model (force negligible, pad resting on the rail: fixed gap): each pad is an
    L, R branch behind the common ammeter resistance, τ = L / (R + n R_amm)."""
    cfg = _no_sequence(default_cfg, **{"pads.count": pads, "electromagnetic.model": "literature",
                                       "simulation.rtol": 1e-8, "simulation.atol_current_A": 1e-9,
                                       "simulation.output_interval_s": 1e-5})
    result = simulate(cfg, duration_s=0.02)
    model = create_model("literature", cfg)
    gap = result.timeseries["gap_m"][0]
    inductance = model.inductance(np.array([gap]))[0][0]
    tau = inductance / (4.5 + pads * 0.125)
    steady = 24.0 / (0.125 + 4.5 / pads)
    t = result.timeseries["t_s"]
    expected = steady * (1 - np.exp(-t / tau))
    error = np.max(np.abs(result.timeseries["ammeter_current_A"] - expected)) / steady
    assert error < RISE_TOLERANCE
    # And it is a real rise: half-way at τ ln 2.
    assert np.interp(tau * np.log(2), t, result.timeseries["ammeter_current_A"]) == \
        pytest.approx(steady / 2, rel=1e-3)


def test_identical_pads_equal_single_equivalent_circuit(default_cfg):
    """n identical pads in parallel = one pad with R/n and L/n (area A_g/n) behind the same
    ammeter."""
    n = 5
    many = _no_sequence(default_cfg, **{"pads.count": n, "electromagnetic.model": "literature"})
    one = _no_sequence(default_cfg, **{"pads.count": 1, "electromagnetic.model": "literature",
                                       "pads.defaults.resistance_ohm": 4.5 / n,
                                       "pads.defaults.air_gap_area_m2": 0.0037 / n})
    a = simulate(many, duration_s=0.05).timeseries
    b = simulate(one, duration_s=0.05).timeseries
    np.testing.assert_allclose(a["ammeter_current_A"], b["ammeter_current_A"], rtol=1e-5,
                               atol=1e-6)


def test_per_pad_override_changes_only_that_pad(default_cfg):
    cfg = _no_sequence(default_cfg, **{"pads.count": 4})
    cfg = cfg.with_changes(**{"pads.overrides": [{"pad": 3, "resistance_ohm": 6.0}]})
    ts = simulate(cfg, duration_s=0.3).timeseries
    currents = [ts[f"pad{k}_current_A"][-1] for k in range(1, 5)]
    assert currents[0] == pytest.approx(currents[1], rel=1e-9)
    assert currents[0] == pytest.approx(currents[3], rel=1e-9)
    assert currents[2] < 0.8 * currents[0]
    # Node voltage is common: R_k i_k equal at steady state.
    assert 6.0 * currents[2] == pytest.approx(4.5 * currents[0], rel=1e-6)


def test_thermal_drift_lowers_current(default_cfg):
    cfg = _no_sequence(default_cfg, **{"pads.count": 2, "electromagnetic.model": "literature",
                                       "pads.defaults.thermal.enabled": True,
                                       "pads.defaults.thermal.heat_capacity_J_per_K": 50.0})
    ts = simulate(cfg, duration_s=3.0).timeseries
    i_early = np.interp(0.2, ts["t_s"], ts["ammeter_current_A"])
    assert ts["ammeter_current_A"][-1] < 0.99 * i_early
    assert ts["pad1_temperature_C"][-1] > 20.5


def test_mutual_inductance_slows_common_mode_rise(default_cfg):
    base = _no_sequence(default_cfg, **{"pads.count": 3, "electromagnetic.model": "literature"})
    coupled = base.with_changes(**{"circuit.mutual_inductance_H": 0.004})
    a = simulate(base, duration_s=0.004).timeseries["ammeter_current_A"][-1]
    b = simulate(coupled, duration_s=0.004).timeseries["ammeter_current_A"][-1]
    assert b < 0.9 * a


def test_current_limit_caps_supply_current(default_cfg):
    cfg = _no_sequence(default_cfg, **{"circuit.current_limit_A": 30.0,
                                       "electromagnetic.model": "literature"})
    ts = simulate(cfg, duration_s=0.3).timeseries
    assert ts["ammeter_current_A"].max() < 30.0 * 1.01
    assert ts["supply_voltage_V"][-1] < 24.0
