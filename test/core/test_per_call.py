"""Per-call shortcuts that must not change an answer: EM models copied from an earlier build
of an unchanged configuration (and rebuilt from a changed one), the sequence's probe as a
predicate of its update, the exact ∂f/∂t of the compiled integrator, the small-angle cos/sin,
the recorder's row assembled in place and the sequence's packed actuator columns."""
import copy
import os

import numpy as np
import pytest
from pydantic import ValidationError

from magbrake_sim import Rig, compiled, load_config
from magbrake_sim.circuit import (
    PROFILE_HOLD,
    PROFILE_LINEAR,
    PROFILE_STEPS,
    profile_rate,
    profile_value,
)
from magbrake_sim.compiled.layout import EM_INDUCTANCE, model_tuple, workspace
from magbrake_sim.compiled.rhs import rhs, time_derivative
from magbrake_sim.kernels import (
    MODE_FORCE,
    MODE_FREE,
    MODE_SERVO,
    actuator_law,
    actuator_law_rate,
    cos_sin,
)
from magbrake_sim.sequence import Observation
from magbrake_sim.simulate import _Recorder

DERIVATIVE_REL = 1e-6  # central differences at h ~ 1e-6 of the scale: measured <= 3e-9


def test_rigs_copy_built_em_models_only_while_the_configuration_is_unchanged(tmp_path):
    cfg = load_config(None).with_changes(**{"pads.count": 3,
                                            "electromagnetic.model": "magnetic_circuit"})
    a, b = Rig(cfg), Rig(cfg)
    assert a.em is not b.em and a.em._guess is not b.em._guess  # run state is per rig
    np.testing.assert_array_equal(a.em.core_bh.nodes_h, b.em.core_bh.nodes_h)
    a.em.evaluate(np.full(3, 4.0), np.zeros((3, 6)))
    assert np.all(b.em._guess == 0.0)  # b's warm start untouched by a's evaluation
    with pytest.raises(ValidationError, match="frozen"):  # a configuration is a value
        cfg.electromagnetic.magnetic_circuit.residual_gap_m *= 2.0
    gap = cfg.electromagnetic.magnetic_circuit.residual_gap_m
    c = Rig(cfg.with_changes(**{"electromagnetic.magnetic_circuit.residual_gap_m": 2.0 * gap}))
    np.testing.assert_array_equal(c.em.params["residual_gap"], 2.0 * a.em.params["residual_gap"])
    # A data file edited between two rigs: rebuilt (by its modification time).
    table = tmp_path / "bh.csv"
    source = cfg.data_path(cfg.electromagnetic.magnetic_circuit.core_bh_file)
    table.write_text(source.read_text())
    cfg2 = cfg.with_changes(**{"electromagnetic.magnetic_circuit.core_bh_file": str(table)})
    d = Rig(cfg2)
    lines = source.read_text().splitlines()
    header, rows = lines[0], [r.split(",") for r in lines[1:] if r.strip()]
    table.write_text("\n".join([header] + [f"{float(h) * 2.0},{b_}" for h, b_ in rows]) + "\n")
    stamp = table.stat().st_mtime_ns + 10**9
    os.utime(table, ns=(stamp, stamp))
    e = Rig(cfg2)
    assert e.em is not d.em and not np.array_equal(e.em.core_bh.nodes_h, d.em.core_bh.nodes_h)


def _observation(n, t, gap, rate=0.0, contact=True, supply=10.0, supply_rate=0.0):
    return Observation(t, np.full(n, gap), np.full(n, rate), np.full(n, contact), supply,
                       supply_rate)


def _probe_by_trial(seq, obs) -> bool:
    """What probe answered before: update on a copy, then whether anything changed."""
    trial = copy.deepcopy(seq)
    phase = trial.phase
    return trial.update(obs) or trial.phase != phase


@pytest.mark.parametrize("after", ["lift", "release"])
def test_probe_is_the_update_predicate_through_a_whole_sequence(after):
    cfg = load_config(None).with_changes(**{
        "pads.count": 3, "electromagnetic.model": "lumped", "sequence.after_detachment": after,
        "sequence.detachments": 2, "sequence.dwell_s": 0.0, "sequence.lift_time_s": 0.02,
        "sequence.contact_min_s": 0.01})
    seq = Rig(cfg).sequence
    s = seq.s
    t = 0.0
    # contact (rate not yet steady, then steady), pull below and above the detachment gap
    # (one pad, then all), hold, lower (one pad lands, then all), dwell, second cycle, done.
    for _ in range(2000):
        phase = seq.phase
        t += 1e-3
        if phase == "contact":
            obs = _observation(3, t, 0.0, supply_rate=0.0 if t > s.contact_min_s else 1e3)
        elif phase == "pull":
            gaps = np.array([2.0, 0.5, 0.5]) * s.detachment_gap_m \
                if t < seq.phase_start_s + 0.005 else np.full(3, 2.0 * s.detachment_gap_m)
            obs = Observation(t, gaps, np.zeros(3), gaps < s.detachment_gap_m, 10.0, 0.0)
        elif phase == "lower":
            contact = np.array([True, False, False]) if t < seq.phase_start_s + 0.01 else \
                np.ones(3, bool)
            obs = Observation(t, np.where(contact, 0.0, 1e-3), np.zeros(3), contact, 10.0, 0.0)
        else:
            obs = _observation(3, t, 1e-3, contact=False)
        expected = _probe_by_trial(seq, obs)
        assert seq.probe(obs) == expected, (phase, t)
        seq.update(obs)
        if seq.finished:
            break
    assert seq.finished and len(seq.detachments) == 6


def test_exact_time_derivatives_are_the_laws_derivatives():
    columns = np.array([[MODE_FORCE, 100.0, 2e4, 0.1, 0.0, 0.0, 0.0],
                        [MODE_SERVO, 0.0, 0.0, 0.1, 5e-3, -4e-3, 0.3],
                        [MODE_FREE, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    gap, gap_rate = np.array([1e-4, 2e-3, 0.0]), np.array([0.0, 0.01, 0.0])
    omega, stiffness, damping = 40.0, 2e5, 3e3
    t, h = 0.13, 1e-7
    plus, minus, rate = np.empty(3), np.empty(3), np.empty(3)
    actuator_law(t + h, gap, gap_rate, columns, omega, stiffness, damping, plus)
    actuator_law(t - h, gap, gap_rate, columns, omega, stiffness, damping, minus)
    actuator_law_rate(t, columns, omega, stiffness, damping, rate)
    np.testing.assert_allclose(rate, (plus - minus) / (2 * h), rtol=DERIVATIVE_REL, atol=1e-6)
    times, values = np.array([0.0, 0.2, 0.5]), np.array([24.0, 30.0, 12.0])
    for kind, expected in ((PROFILE_LINEAR, (30.0 - 24.0) / 0.2), (PROFILE_STEPS, 0.0),
                           (PROFILE_HOLD, 0.0)):
        assert profile_rate(kind, times, values, 0.1) == pytest.approx(expected, rel=1e-12)
    numeric = (profile_value(PROFILE_LINEAR, times, values, 0.3 + h)
               - profile_value(PROFILE_LINEAR, times, values, 0.3 - h)) / (2 * h)
    assert profile_rate(PROFILE_LINEAR, times, values, 0.3) == pytest.approx(numeric, rel=1e-6)
    assert profile_rate(PROFILE_LINEAR, times, values, 0.7) == 0.0  # held after the table


def test_compiled_time_derivative_is_the_rhs_derivative():
    """∂f/∂t of the compiled integrator against a central difference of its RHS in t, with
    a pull ramp and a servo running and a ramping supply."""
    cfg = load_config(None).with_changes(**{
        "pads.count": 2, "electromagnetic.model": "lumped", "supply.profile": "ramp",
        "supply.ramp_start_s": 0.0, "supply.ramp_end_s": 1.0,
        "supply.ramp_end_voltage_V": 30.0})
    rig = Rig(cfg)
    seq = rig.sequence
    seq.mode[:] = [MODE_FORCE, MODE_SERVO]
    seq.force_start_N[:] = 500.0
    seq.force_rate_N_s[:] = 3e4
    seq.target_goal_m[:], seq.target_a_m[:], seq.target_b_m_s[:] = 5e-3, -4e-3, 0.2
    state = rig.initial_state()
    state.branch_current_A[:] = 4.0
    y = rig.pack(state)[:rig.ode_size]
    model = model_tuple(rig, compiled.compiled_em(rig.em))
    ws = workspace(rig.pads, rig.mechanics.contact_points.shape[1])
    t, h = 0.05, 1e-7
    f_plus, f_minus, power = np.empty_like(y), np.empty_like(y), np.empty(3)
    rhs(t + h, y, np.nan, model, ws, f_plus, power)
    rhs(t - h, y, np.nan, model, ws, f_minus, power)
    rhs(t, y, np.nan, model, ws, np.empty_like(y), power)
    dfdt = np.empty_like(y)
    time_derivative(t, model, ws.em_out[:, EM_INDUCTANCE].copy(), np.empty(y.size), dfdt)
    numeric = (f_plus - f_minus) / (2 * h)
    np.testing.assert_allclose(dfdt, numeric, rtol=DERIVATIVE_REL,
                               atol=DERIVATIVE_REL * np.abs(numeric).max())
    assert np.count_nonzero(dfdt) == 4  # two currents, two vertical velocities


def test_small_angle_cos_sin_is_libm_to_rounding():
    for x in np.r_[np.linspace(-1e-3, 1e-3, 2001), 0.0, -0.0, 1e-300, 0.3, -2.0]:
        c, s = cos_sin(x)
        assert c == pytest.approx(np.cos(x), rel=2.3e-16, abs=0.0)
        assert s == pytest.approx(np.sin(x), rel=2.3e-16, abs=0.0)
    assert cos_sin(0.0) == (1.0, 0.0)


def test_rig_model_given_explicitly_is_described_by_itself():
    cfg = load_config(None).with_changes(**{"pads.count": 2, "electromagnetic.model": "lumped"})
    rig = Rig(cfg)
    em = copy.deepcopy(rig.em)
    em.alpha = 2.0
    explicit = Rig(cfg, em=em)
    assert explicit.model_parameters() == em.describe()
    assert explicit.model_parameters()["alpha"] == 2.0 != rig.model_parameters()["alpha"]


@pytest.mark.parametrize("thermal", [False, True])
def test_recorder_row_is_the_per_quantity_assembly(thermal):
    cfg = load_config(None).with_changes(**{"pads.count": 3, "electromagnetic.model": "lumped",
                                            "pads.defaults.thermal.enabled": thermal})
    rig = Rig(cfg)
    state = rig.initial_state()
    state.branch_current_A[:] = [4.0, 3.5, 4.2]
    state.mech.position_m[:, 1] += [1e-4, 0.0, 3e-4]
    state.mech.velocity_m_s[:, 1] = [1e-3, 0.0, -2e-3]
    state.temperature_C[:] = [21.0, 22.0, 23.0]
    rig.sequence.mode[:] = MODE_FORCE
    rig.sequence.force_start_N[:] = [100.0, 200.0, 300.0]
    recorder = _Recorder(rig, 1e-3)
    magnetic = recorder.sample(state, 24.0, None)
    i, pose, rate, expected_magnetic = rig.magnetics(state)
    actuator = rig.sequence.actuator_force(state.t_s, pose[:, 1], rate[:, 1])
    contact = rig.mechanics.contact_forces(state.mech)[0]
    supply = rig.circuit.supply_current(state.branch_current_A)
    expected = [np.array([state.t_s, rig.circuit.effective_supply_voltage(24.0, supply), supply,
                          actuator[0], pose[0, 1]]),
                np.stack([i, pose[:, 1], expected_magnetic.force_N[:, 1], contact[:, 1],
                          actuator], axis=1).ravel()]
    if thermal:
        expected.append(state.temperature_C)
    row = recorder.rows[-1]
    assert row.tobytes() == np.concatenate(expected).tobytes()
    assert row.size == len(recorder.columns)
    assert magnetic.force_N.tobytes() == expected_magnetic.force_N.tobytes()
    table = recorder.table()
    assert list(table) == recorder.columns
    assert all(table[name][0] == row[k] for k, name in enumerate(recorder.columns))


def test_actuator_columns_are_the_modes_column_by_column():
    cfg = load_config(None).with_changes(**{"pads.count": 4, "electromagnetic.model": "lumped"})
    seq = Rig(cfg).sequence
    seq.mode[:] = [MODE_FORCE, MODE_SERVO, MODE_FREE, MODE_FORCE]
    for k, name in enumerate(("force_start_N", "force_rate_N_s", "mode_start_s",
                              "target_goal_m", "target_a_m", "target_b_m_s")):
        getattr(seq, name)[:] = np.arange(4) * 0.1 + k
    columns = seq.actuator_columns()
    assert columns.dtype == np.float64 and columns.flags.c_contiguous
    assert columns.shape == (4, 7)
    for c, values in enumerate((seq.mode, seq.force_start_N, seq.force_rate_N_s,
                                seq.mode_start_s, seq.target_goal_m, seq.target_a_m,
                                seq.target_b_m_s)):
        assert columns[:, c].tobytes() == np.asarray(values, float).tobytes()
