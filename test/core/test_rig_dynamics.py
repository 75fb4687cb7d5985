"""Coupled behaviour: detachment force, current transient, energy balance, contact,
integrator agreement."""
import numpy as np
import pytest

from magbrake_sim import Rig, simulate
from magbrake_sim.em import create_model

QUASI_STATIC_TOLERANCE = 0.005  # relative, slow ramp
ENERGY_TOLERANCE = 1e-3  # |residual| relative to the magnetic + mechanical energy moved


def test_quasi_static_detachment_force_is_holding_force_plus_weight(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 1, "sequence.detachments": 1,
                                      "sequence.pull_rate_N_per_s": 2000.0,
                                      "pads.defaults.thermal.enabled": False})
    result = simulate(cfg)
    detachment = result.summary["detachments"][0]
    steady = result.summary["steady_current_A"]
    model = create_model(cfg.electromagnetic.model, cfg)  # the default rig's model
    holding = -model.evaluate([steady], np.zeros((1, 6))).force_N[0, 1]
    weight = 30.0 * 9.81
    assert detachment["load_cell_N"] == pytest.approx(holding + weight, rel=QUASI_STATIC_TOLERANCE)
    assert holding > 10 * weight  # the test is about the magnet, not the weight


def test_current_rises_at_detachment_then_relaxes(default_cfg, default_run):
    s, ts = default_run.summary, default_run.timeseries
    steady = s["steady_current_A"]
    # The contact phase ends once |dI/dt| / I < steady_current_tolerance_per_s: an exponential
    # approach with the common-mode time constant τ = L_inc / (R + n R_amm) is then within
    # tolerance × τ of its end value (1.3e-4 for the flux map's 36 mH at contact); ×1.5 for
    # the heating meanwhile and the step's overshoot of the threshold.
    cfg = default_cfg
    n = cfg.pads.count
    pose = np.zeros((n, 6))
    l_inc = create_model(cfg.electromagnetic.model, cfg).evaluate(
        np.full(n, steady / n), pose).incremental_inductance_H[0]
    tau = l_inc / (cfg.pads.defaults.resistance_ohm + n * cfg.circuit.ammeter_resistance_ohm)
    settle = 1.5 * cfg.sequence.steady_current_tolerance_per_s * tau
    assert steady == pytest.approx(s["steady_current_expected_A"], rel=settle)
    assert settle < 1e-3  # the default rig's contact current is steady to 0.1 %
    assert len(s["detachments"]) == 2
    t_detach = s["detachments"][0]["t_s"]
    t = ts["t_s"]
    i = ts["ammeter_current_A"]
    window = (t > t_detach) & (t < t_detach + 0.05)
    k_peak = np.argmax(np.where(window, i, -np.inf))
    assert i[k_peak] > 2.0 * steady  # flux linkage is kept while the inductance collapses
    assert t[k_peak] - t_detach < 0.03
    # Before lowering starts, the current is back at its steady value.
    t_lower = next(p["t_s"] for p in s["phases"] if p["phase"] == "lower")
    assert np.interp(t_lower - 1e-3, t, i) == pytest.approx(steady, rel=0.01)
    # The pad stayed up meanwhile, and its gap is what the sequence asked.
    assert np.interp(t_lower - 1e-3, t, ts["gap_m"]) == pytest.approx(0.01, rel=0.05)


def test_energy_balance_over_whole_run(default_run):
    e = default_run.summary["energy_balance"]
    moved = abs(e["mechanical_work_J"]) + abs(e["magnetic_energy_J"])
    assert moved > 10.0  # a real exchange between circuit, field and mechanics
    residual = (e["supply_J"] - e["resistive_loss_J"] - e["magnetic_energy_J"]
                - e["mechanical_work_J"])
    assert residual == pytest.approx(e["residual_J"])
    assert abs(residual) < ENERGY_TOLERANCE * moved


def test_energy_balance_fixed_step(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 2, "sequence.detachments": 1})
    e = simulate(cfg, method="fixed").summary["energy_balance"]
    moved = abs(e["mechanical_work_J"]) + abs(e["magnetic_energy_J"])
    assert abs(e["residual_J"]) < 20 * ENERGY_TOLERANCE * moved  # first-order scheme


def test_contact_never_pulls_and_load_cell_reads_the_actuator(default_cfg, default_run):
    ts, s = default_run.timeseries, default_run.summary
    for k in range(1, 11):
        assert ts[f"pad{k}_contact_force_N"].min() >= 0.0
    # The load cell reads the sequence's actuator force: nothing before the pull, then the
    # force ramp until pad 1 detaches, whose value there is the reported detachment force.
    seq, t = default_cfg.sequence, ts["t_s"]
    t_pull = next(p["t_s"] for p in s["phases"] if p["phase"] == "pull")
    t_detach, load_detach = s["detachments"][0]["t_s"], s["detachments"][0]["load_cell_N"]
    assert t_pull > 0.0 and np.all(ts["load_cell_N"][t < t_pull] == 0.0)
    ramp = (t >= t_pull) & (t <= t_detach)
    assert ramp.sum() > 100
    np.testing.assert_allclose(ts["pad1_load_cell_N"][ramp], seq.pull_start_N
                               + seq.pull_rate_N_per_s * (t[ramp] - t_pull), rtol=1e-9)
    assert load_detach == pytest.approx(seq.pull_start_N
                                        + seq.pull_rate_N_per_s * (t_detach - t_pull), rel=1e-9)
    np.testing.assert_array_equal(ts["load_cell_N"], ts["pad1_load_cell_N"])  # README: pad 1
    # In contact, the contact force carries magnet + weight + pull.
    contact = ts["pad1_contact_force_N"] > 0
    balance = (ts["pad1_contact_force_N"] + ts["pad1_em_force_N"] + ts["pad1_load_cell_N"]
               - 30.0 * 9.81)
    # Steady: at rest, not while landing (a bounce passes through zero speed with the
    # contact force still far from its end value: m a, not a balance error).
    speed = np.gradient(ts["pad1_gap_m"], ts["t_s"])
    inertia = 30.0 * np.abs(np.gradient(speed, ts["t_s"]))
    steady = contact & (np.abs(speed) < 1e-5) & (inertia < 1.0)
    assert steady.sum() > 0.5 * contact.sum()
    assert np.abs(balance[steady]).max() < 5.0


def test_contact_points_restore_a_tilted_pad(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 2, "sequence.enabled": False})
    rig = Rig(cfg)
    state = rig.initial_state()
    state.mech.angles_rad[:, 0] = [2e-4, -1e-4]  # roll
    state.mech.angles_rad[:, 2] = [1e-4, 3e-4]  # pitch
    moment_seen = False
    for _ in range(2000):
        state = rig.step(state, 5e-5)
        moment_seen |= bool(np.any(np.abs(rig.mechanics.contact_forces(state.mech)[1]) > 1.0))
    assert moment_seen
    # Roll and pitch are restored by the contact points; yaw has no restoring moment (it
    # only creeps through friction as the pad rocks), so it just stays small.
    np.testing.assert_allclose(state.mech.angles_rad[:, [0, 2]], 0.0, atol=2e-6)
    assert np.abs(state.mech.angles_rad[:, 1]).max() < 1e-3


# (step [s], peak-current tolerance) per model. The magnetic circuit's error is not monotone
# below 1e-4 s (below); the flux map's broad peak lags the reference by several steps (the
# scheme is first order), the magnetic circuit's by less than one. Last: the bound on the
# peak's time shift as (steps, seconds), the larger applies.
FIXED_STEP_CASES = {"magnetic_circuit": (((1e-4, 0.005), (2.5e-5, 0.0025)), (3, 0.0)),
                    "flux_map": (((1e-4, 0.015), (2.5e-5, 0.0075)), (10, 0.0))}


@pytest.mark.parametrize("model", sorted(FIXED_STEP_CASES))
def test_fixed_step_agrees_with_stiff(default_cfg, model):
    """The partitioned fixed-step scheme (the ROS graph's) agrees with the stiff integrator on
    the detachment transient. Its error is not monotone in the step below 1e-4 s for the
    magnetic circuit: sequence transitions snap to step ends, which quantises the detachment
    instant; the bound holds. ``flux_map`` is the default rig's model."""
    cfg = default_cfg.with_changes(**{"pads.count": 1, "sequence.detachments": 1,
                                      "sequence.dwell_s": 0.0, "sequence.lift_time_s": 0.05,
                                      "pads.defaults.thermal.enabled": False,
                                      "simulation.rtol": 1e-7, "electromagnetic.model": model})
    reference = simulate(cfg, method="stiff").summary
    steps, (lag_steps, lag_s) = FIXED_STEP_CASES[model]
    for dt, tolerance in steps:
        s = simulate(cfg.with_changes(**{"simulation.fixed_step_s": dt}), method="fixed").summary
        assert s["peak_current_A"] == pytest.approx(reference["peak_current_A"], rel=tolerance)
        assert abs(s["t_peak_current_s"] - reference["t_peak_current_s"]) < max(
            lag_steps * dt, lag_s)
        assert s["detachments"][0]["load_cell_N"] == pytest.approx(
            reference["detachments"][0]["load_cell_N"], rel=1e-3)


def test_friction_decelerates_sliding_pad_by_f_of_s(default_cfg):
    """A pad sliding along the rail in contact: tangential deceleration f(s) F_n / m."""
    cfg = default_cfg.with_changes(**{"pads.count": 1})
    rig = Rig(cfg)
    state = rig.initial_state()
    speed = 0.05  # m/s, on the table between 0.01 (f = 0.25) and 0.1 (f = 0.2)
    state.mech.velocity_m_s[:, 0] = speed
    force, _, normal = rig.mechanics.contact_forces(state.mech)
    f_expected = np.interp(speed, [0.01, 0.1], [0.25, 0.2])
    assert normal.sum() == pytest.approx(30.0 * 9.81, rel=1e-6)  # resting under its weight
    assert force[0, 0] == pytest.approx(-f_expected * normal.sum(), rel=1e-9)
    assert force[0, 2] == 0.0


# Against Radau at the same rtol (1e-5): the multistep methods' own error, measured on this
# case within 2e-4 in the peak and 4e-4 in the detachment force.
STIFF_SOLVER_RTOL = 2e-3


@pytest.mark.parametrize("solver", ["BDF", "LSODA"])
def test_stiff_solvers_agree_with_radau(default_cfg, solver):
    """simulation.stiff_solver: BDF and LSODA run the same detachment test as Radau."""
    cfg = default_cfg.with_changes(**{"pads.count": 1, "sequence.detachments": 1,
                                      "pads.defaults.thermal.enabled": False,
                                      "electromagnetic.model": "magnetic_circuit"})
    radau = simulate(cfg, method="stiff").summary
    other = simulate(cfg.with_changes(**{"simulation.stiff_solver": solver}),
                     method="stiff").summary
    assert other["integrator"]["integrator"] == solver
    assert other["peak_current_A"] == pytest.approx(radau["peak_current_A"],
                                                    rel=STIFF_SOLVER_RTOL)
    assert abs(other["t_peak_current_s"] - radau["t_peak_current_s"]) < 1e-3
    assert other["detachments"][0]["load_cell_N"] == pytest.approx(
        radau["detachments"][0]["load_cell_N"], rel=STIFF_SOLVER_RTOL)
    e = other["energy_balance"]
    assert abs(e["residual_J"]) < 5 * ENERGY_TOLERANCE * (abs(e["mechanical_work_J"])
                                                         + abs(e["magnetic_energy_J"]))
