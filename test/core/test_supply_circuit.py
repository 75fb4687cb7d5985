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
    assert result.timeseries["ammeter_current_A"][-1] == pytest.approx(expected,
                                                                       rel=STEADY_TOLERANCE)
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


PROFILE_TOLERANCE = 1e-3  # relative: current against V / R after > 30 L/R time constants


def _profile_case(tmp_path, profile):
    """(configuration changes, V(t)) of each supply profile; the CSV one writes its file."""
    if profile == "steps":
        changes = {"supply.profile": "steps", "supply.voltage_V": 24.0,
                   "supply.steps": [{"t_s": 0.1, "voltage_V": 12.0},
                                    {"t_s": 0.2, "voltage_V": 18.0}]}
        return changes, lambda t: np.where(t < 0.1, 24.0, np.where(t < 0.2, 12.0, 18.0))
    if profile == "ramp":
        changes = {"supply.profile": "ramp", "supply.voltage_V": 6.0,
                   "supply.ramp_start_s": 0.05, "supply.ramp_end_s": 0.25,
                   "supply.ramp_end_voltage_V": 24.0}
        return changes, lambda t: np.interp(t, [0.05, 0.25], [6.0, 24.0])
    times, volts = [0.0, 0.08, 0.16, 0.3], [10.0, 24.0, 24.0, 16.0]
    path = tmp_path / "supply.csv"
    rows = "".join(f"{t},{v}\n" for t, v in zip(times, volts, strict=True))
    path.write_text("t_s,voltage_V\n" + rows)
    return ({"supply.profile": "csv", "supply.csv_file": str(path)},
            lambda t: np.interp(t, times, volts))


@pytest.mark.parametrize("method", ["stiff", "compiled"])
@pytest.mark.parametrize("profile", ["steps", "ramp", "csv"])
def test_supply_profiles_drive_the_run(default_cfg, tmp_path, profile, method):
    """The recorded supply voltage is the profile's V(t), and the ammeter current follows it
    as a first-order L/R circuit: V / R where V holds, the ramp's current lagging by L/R."""
    changes, expected = _profile_case(tmp_path, profile)
    cfg = _no_sequence(default_cfg, **{"pads.count": 1, "electromagnetic.model": "lumped",
                                       **changes})
    result = simulate(cfg, duration_s=0.3, method=method)
    assert result.summary["method"] == method
    ts = result.timeseries
    t, v, i = ts["t_s"], ts["supply_voltage_V"], ts["ammeter_current_A"]
    off_steps = np.min(np.abs(t[:, None] - np.array([0.1, 0.2])[None]), axis=1) > 1e-6
    np.testing.assert_allclose(v[off_steps], expected(t[off_steps]), rtol=1e-9, atol=1e-9)
    resistance = 4.5 + 0.125
    inductance = create_model("lumped", cfg).evaluate(
        [1.0], np.array([[0.0, ts["gap_m"][-1], 0, 0, 0, 0]])).incremental_inductance_H[0]
    tau = inductance / resistance
    if profile == "steps":  # each plateau's end: settled on its V / R
        for t_end, volts in ((0.1, 24.0), (0.2, 12.0), (0.3, 18.0)):
            assert np.interp(t_end - 1e-3, t, i) == pytest.approx(volts / resistance,
                                                                  rel=PROFILE_TOLERANCE)
    elif profile == "ramp":  # i = (V(t - τ)) / R on the ramp, V_end / R after it
        for tt in (0.15, 0.2):
            assert np.interp(tt, t, i) == pytest.approx(expected(tt - tau) / resistance,
                                                        rel=PROFILE_TOLERANCE)
        assert i[-1] == pytest.approx(24.0 / resistance, rel=PROFILE_TOLERANCE)
    else:  # held at 24 V between 0.08 and 0.16 s, then falling with the interpolation
        assert np.interp(0.16, t, i) == pytest.approx(24.0 / resistance, rel=PROFILE_TOLERANCE)
        assert np.interp(0.28, t, i) == pytest.approx(expected(0.28 - tau) / resistance,
                                                      rel=PROFILE_TOLERANCE)


THERMAL_RTOL = 1e-4  # against an independent integration of the same two equations


@pytest.mark.parametrize("method", ["stiff", "compiled"])
def test_winding_heating_follows_r_of_t(default_cfg, method):
    """One pad at rest (lumped model: constant L at contact), winding heating on: the run
    solves L di/dt = V - (R_amm + R(T)) i and C dT/dt = R(T) i² - (T - T_a) / R_th with
    R(T) = R_20 (1 + α (T - 20 °C)); scipy's solve_ivp of the same two equations is the
    reference, and the end current gives R(T) back."""
    from scipy.integrate import solve_ivp

    thermal = {"enabled": True, "heat_capacity_J_per_K": 2.0, "thermal_resistance_K_per_W": 0.5,
               "ambient_temperature_C": 25.0, "initial_temperature_C": 20.0,
               "resistance_temperature_coefficient_per_K": 0.00393}
    cfg = _no_sequence(default_cfg, **{"pads.count": 1, "electromagnetic.model": "lumped",
                                       **{f"pads.defaults.thermal.{k}": v
                                          for k, v in thermal.items()},
                                       "simulation.rtol": 1e-7})
    ts = simulate(cfg, duration_s=2.0, method=method).timeseries
    r20, alpha, r_amm, volts = 4.5, thermal["resistance_temperature_coefficient_per_K"], 0.125, 24.0
    inductance = create_model("lumped", cfg).evaluate(
        [1.0], np.array([[0.0, ts["gap_m"][-1], 0, 0, 0, 0]])).incremental_inductance_H[0]

    def resistance(temperature_C):
        return r20 * (1.0 + alpha * (temperature_C - 20.0))

    def rates(_t, y):
        i, temperature = y
        return [(volts - (r_amm + resistance(temperature)) * i) / inductance,
                (resistance(temperature) * i ** 2 - (temperature - 25.0) / 0.5) / 2.0]

    reference = solve_ivp(rates, (0.0, 2.0), [0.0, 20.0], t_eval=ts["t_s"], rtol=1e-10,
                          atol=1e-10, method="Radau")
    np.testing.assert_allclose(ts["ammeter_current_A"][10:], reference.y[0][10:],
                               rtol=THERMAL_RTOL)
    rise = ts["pad1_temperature_C"] - 20.0
    np.testing.assert_allclose(rise, reference.y[1] - 20.0, rtol=THERMAL_RTOL, atol=1e-4)
    assert rise[-1] > 30.0  # a real drift: R up by more than 10 %
    end_resistance = volts / ts["ammeter_current_A"][-1] - r_amm
    assert end_resistance == pytest.approx(resistance(ts["pad1_temperature_C"][-1]), rel=1e-4)


@pytest.mark.parametrize("limit_A", [None, 30.0])
def test_diagonal_backward_euler_step_equals_the_general_solve(default_cfg, limit_A):
    """Parallel pads without coupling take the O(n) Sherman-Morrison step; it must equal the
    dense solve of the same backward-Euler system (the path every other topology takes), also
    with the current limit's fold-back active."""
    from magbrake_sim.circuit import SupplyCircuit

    cfg = default_cfg.with_changes(**{"pads.count": 10, "circuit.current_limit_A": limit_A})
    circuit = SupplyCircuit(cfg)
    assert circuit.diagonal
    rng = np.random.default_rng(7)
    j0 = rng.uniform(3.0, 5.0, 10)  # sum 40 A: above the 30 A limit
    temperature = rng.uniform(20.0, 80.0, 10)
    inductance = rng.uniform(0.05, 0.4, 10)
    emf = rng.normal(0.0, 0.5, 10)
    fast = circuit.step(1e-3, 24.0, j0, temperature, inductance, emf)
    circuit._diagonal = False  # the general path on the same circuit
    dense = circuit.step(1e-3, 24.0, j0, temperature, inductance, emf)
    np.testing.assert_allclose(fast[0], dense[0], rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(fast[1], dense[1], rtol=1e-12, atol=0.0)
    assert not np.allclose(fast[0], j0)  # the step moved the currents
