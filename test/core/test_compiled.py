"""method="compiled" (the numba Rosenbrock-W integrator) against the stiff integrator on the
whole detachment test (contact until steady current, pull ramp, detachment, lift, lower).

The reference is the stiff integrator at rtol 1e-8; the compiled run uses the default
rtol 1e-5. Tolerances below are about 2-3 times the differences measured when they were
set (magnetic_circuit, table, lumped; 1 and 10 pads), listed next to each. Absolute times
are compared from the start of the pull: the end of the contact phase (|dI/dt| <= 2 %/s of
I) is ill-conditioned, an rtol-sized current error moves it by ~1 ms.
"""
import functools

import numpy as np
import pytest

from magbrake_sim import Rig, compiled, load_config, simulate
from magbrake_sim.compiled.groups import PadGroups
from magbrake_sim.compiled.layout import PER_PAD_FIELDS, Model, model_tuple, workspace
from magbrake_sim.compiled.rhs import rhs
from magbrake_sim.errors import ModelError, SolverError
from magbrake_sim.sequence import MODE_FORCE, MODE_FREE, MODE_SERVO
from magbrake_sim.simulate import absolute_tolerances

DURATION_S = 0.45
STEADY_REL = 2e-5  # measured <= 7e-6
PEAK_REL = 2.5e-3  # measured <= 1.0e-3 (table, 1 pad)
PEAK_TIME_S = 5e-4  # peak time after detachment; measured <= 1.9e-4 s (table, 1 pad)
DETACH_TIME_S = 1.5e-5  # detachment time after the pull start; measured <= 5 µs (table)
# flux_map: measured 3.2e-5 s (1 pad; stiff at rtol 1e-5: 5.5e-6 s), 2e-4 of the time from the
# pull start, as its detachment load (2.0e-4): the map's linear continuation below y = 0 puts a
# kink in F(y) at the contact, where the second-order method's error estimate is poorest.
DETACH_TIME_FLUX_MAP_S = 7e-5
DETACH_LOAD_REL = 5e-4  # measured <= 1.9e-4 (lumped)
ENERGY_RESIDUAL = 2e-3  # |residual| / energy moved; measured <= 6.8e-4 (stiff 1e-3 bound)
WORK_REL = 4e-3  # mechanical work; measured <= 1.8e-3 (table, 10 pads)


def _case(model: str, pads: int):
    return load_config(None).with_changes(**{
        "pads.count": pads, "electromagnetic.model": model,
        "pads.defaults.thermal.enabled": False, "sequence.detachments": 1,
        "sequence.lift_time_s": 0.05, "sequence.dwell_s": 0.0})


@functools.lru_cache(maxsize=None)
def _runs(model: str, pads: int):
    cfg = _case(model, pads)
    reference = simulate(cfg.with_changes(**{"simulation.rtol": 1e-8}), method="stiff",
                         duration_s=DURATION_S)
    return reference, simulate(cfg, method="compiled", duration_s=DURATION_S)


def _pull_start(summary) -> float:
    return next(p["t_s"] for p in summary["phases"] if p["phase"] == "pull")


@pytest.mark.parametrize("pads", [1, 10])
@pytest.mark.parametrize("model", ["magnetic_circuit", "table", "lumped", "flux_map"])
def test_compiled_matches_stiff_on_the_detachment_test(model, pads):
    reference, result = _runs(model, pads)
    ref, got = reference.summary, result.summary
    assert got["method"] == "compiled" and got["integrator"]["steps"] > 50
    assert [p["phase"] for p in got["phases"]] == [p["phase"] for p in ref["phases"]]
    assert got["steady_current_A"] == pytest.approx(ref["steady_current_A"], rel=STEADY_REL)
    assert got["peak_current_A"] == pytest.approx(ref["peak_current_A"], rel=PEAK_REL)
    assert len(got["pad_detachments"]) == len(ref["pad_detachments"]) == pads
    d_got, d_ref = got["detachments"][0], ref["detachments"][0]
    assert d_got["load_cell_N"] == pytest.approx(d_ref["load_cell_N"], rel=DETACH_LOAD_REL)
    detach_time_s = DETACH_TIME_FLUX_MAP_S if model == "flux_map" else DETACH_TIME_S
    assert abs((d_got["t_s"] - _pull_start(got))
               - (d_ref["t_s"] - _pull_start(ref))) < detach_time_s
    if model != "lumped":  # Eq 15 holds nothing at contact: the current has no peak to time
        assert abs((got["t_peak_current_s"] - d_got["t_s"])
                   - (ref["t_peak_current_s"] - d_ref["t_s"])) < PEAK_TIME_S
    e_got, e_ref = got["energy_balance"], ref["energy_balance"]
    moved = abs(e_ref["mechanical_work_J"]) + abs(e_ref["magnetic_energy_J"])
    assert abs(e_got["residual_J"]) < ENERGY_RESIDUAL * moved
    assert abs(e_got["mechanical_work_J"] - e_ref["mechanical_work_J"]) < WORK_REL * moved
    assert e_got["supply_J"] == pytest.approx(e_ref["supply_J"], rel=WORK_REL)


@pytest.mark.parametrize("pads", [1, 10])
def test_compiled_timeseries_follow_stiff(pads):
    """The output grid: same columns and times; current, gap and EM force agree during the
    pull, before the detachment (measured: current <= 7e-7 of its peak, gap <= 4e-11 m, EM
    force <= 4e-7 of its largest value)."""
    reference, result = _runs("magnetic_circuit", pads)
    ts, tr = result.timeseries, reference.timeseries
    assert list(ts) == list(tr)
    np.testing.assert_allclose(ts["t_s"], tr["t_s"], atol=1e-12)
    t_pull = _pull_start(result.summary)
    t_detach = result.summary["detachments"][0]["t_s"]
    quiet = (ts["t_s"] > t_pull + 0.01) & (ts["t_s"] < t_detach - 0.005)
    assert quiet.sum() > 100
    # Compare at the same time since the pull start (the end of contact is ill-conditioned).
    shifted = ts["t_s"][quiet] - t_pull + _pull_start(reference.summary)
    peak = np.abs(tr["ammeter_current_A"]).max()
    for column, tolerance in (("ammeter_current_A", 1e-5 * peak), ("gap_m", 1e-9),
                              ("pad1_em_force_N", 1e-5 * np.abs(tr["pad1_em_force_N"]).max())):
        expected = np.interp(shifted, tr["t_s"], tr[column])
        assert np.abs(ts[column][quiet] - expected).max() < tolerance, column


@pytest.mark.parametrize("model", ["magnetic_circuit", "flux_map"])
def test_compiled_rhs_is_the_rigs(model):
    """The compiled right-hand side equals Rig.derivatives (the stiff path) at a perturbed
    state with pads in every actuator mode: circuit, EM, mechanics and actuator law agree."""
    cfg = _case(model, 3).with_changes(**{"pads.defaults.thermal.enabled": True})
    rig = Rig(cfg)
    seq = rig.sequence
    seq.mode[:] = [MODE_FREE, MODE_FORCE, MODE_SERVO]
    seq.force_start_N[:] = 4000.0
    seq.force_rate_N_s[:] = 3.0e4
    seq.mode_start_s[:] = 0.01
    seq.target_goal_m[:], seq.target_a_m[:], seq.target_b_m_s[:] = 0.01, -0.009, 0.2
    state = rig.initial_state()
    state.branch_current_A[:] = [4.0, 4.5, 5.0]
    state.temperature_C[:] = [20.0, 35.0, 60.0]
    state.mech.position_m[:, 1] += [0.0, 2e-6, 3e-4]
    state.mech.velocity_m_s[:] = [[1e-3, -2e-3, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.05, 1e-3]]
    state.mech.angles_rad[:, 0] = [1e-4, -2e-4, 0.0]
    state.mech.angular_velocity_rad_s[:, 2] = [1e-2, 0.0, -1e-2]
    y = rig.pack(state)[:rig.ode_size]
    t = 0.02
    expected = rig.derivatives(t, y, rig.circuit.profile(t))
    model = model_tuple(rig, compiled.compiled_em(rig.em))
    ws = workspace(rig.pads, rig.mechanics.contact_points.shape[1])
    dy, power = np.empty_like(y), np.empty(3)
    rhs(t, y, np.nan, model, ws, dy, power)
    np.testing.assert_allclose(dy, expected, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(power, rig.power(t, np.r_[y, np.zeros(3)], rig.circuit.profile(t)),
                               rtol=1e-12)
    np.testing.assert_allclose(ws.actuator,
                               seq.actuator_force(t, ws.pose[:, 1], ws.pose_rate[:, 1]),
                               rtol=1e-12)


def test_compiled_refuses_what_it_cannot_run(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 2})
    with pytest.raises(ModelError, match="compiled kernel"):
        simulate(cfg, model="literature", method="compiled", duration_s=0.01)
    with pytest.raises(SolverError, match="parallel"):
        simulate(cfg.with_changes(**{"circuit.topology": "series"}), method="compiled",
                 duration_s=0.01)
    with pytest.raises(SolverError, match="external commands"):
        simulate(cfg, method="compiled", duration_s=0.01,
                 actuator_force_N=lambda t: np.zeros(2))


def test_default_method_is_compiled_where_it_applies_else_stiff(default_cfg):
    """simulation.method auto (the default): compiled for the runs it can do, stiff with the
    reason in the summary for the others (the same ones test_compiled_refuses_... lists)."""
    cfg = default_cfg.with_changes(**{"pads.count": 2})
    assert cfg.simulation.method == "auto"
    summary = simulate(cfg, model="lumped", duration_s=0.01).summary
    assert summary["method"] == "compiled" and "method_fallback" not in summary
    cases = [({"model": "literature"}, "compiled kernel"),
             ({"cfg": cfg.with_changes(**{"circuit.topology": "series"})}, "parallel"),
             ({"supply_voltage_V": lambda t: 24.0}, "external commands")]
    for kwargs, reason in cases:
        run_cfg = kwargs.pop("cfg", cfg)
        summary = simulate(run_cfg, duration_s=0.01, **kwargs).summary
        assert summary["method"] == "stiff" and reason in summary["method_fallback"]
        assert summary["integrator"]["integrator"] == "Radau"


# Interpolated rows vs exact rows, per column, of the column's largest value. Measured (1 and
# 10 pads): <= 8.2e-6 (magnetic_circuit, lumped). The table model keeps exact rows: with
# interpolation its EM force was off by 2.8e-4 (0.8 N in 2791 N) where the gap crosses the
# nodes of its C1 (PCHIP) L(y) table.
ROWS_REL = 3e-5


@pytest.mark.parametrize("model", ["magnetic_circuit", "table", "lumped", "flux_map"])
def test_interpolated_rows_follow_exact_rows(model, monkeypatch):
    """Output rows of steps holding two or more take their gap, EM, contact and actuator forces
    from a quadratic through the step's ends and one midpoint evaluation; they must agree with
    rows evaluated exactly on the dense output (compiled.EXACT_ROWS), every column, through
    the detachment, lift and landing (a contact switch inside such a step must fall back to
    exact rows, or the contact-force columns differ)."""
    _, result = _runs(model, 10)
    monkeypatch.setattr(compiled, "EXACT_ROWS", True)
    exact = simulate(_case(model, 10), method="compiled", duration_s=DURATION_S)
    ts, te = result.timeseries, exact.timeseries
    evaluations = (result.summary["integrator"]["rhs_evaluations"],
                   exact.summary["integrator"]["rhs_evaluations"])
    if model == "table":  # exact rows always
        assert evaluations[0] == evaluations[1]
        for column in te:
            np.testing.assert_array_equal(ts[column], te[column])
        return
    assert evaluations[0] < 0.9 * evaluations[1]
    np.testing.assert_array_equal(ts["t_s"], te["t_s"])
    for column in te:
        scale = max(np.abs(te[column]).max(), 1e-12)
        assert np.abs(ts[column] - te[column]).max() <= ROWS_REL * scale, column


def test_compiled_flux_map_kernel_is_the_model():
    """The compiled flux-map kernel (bicubic patches from the FITPACK coefficients; what
    FluxMapModel.evaluate runs) equals FluxMapModel.evaluate_reference (scipy's
    RectBivariateSpline) over currents beyond the map (both signs), gaps from penetration below
    the map (the linear continuation) to past its end."""
    from magbrake_sim.em import create_model
    from magbrake_sim.em.flux_map_kernel import flux_map_packed
    from magbrake_sim.em.magnetic_circuit import OUT_COLUMNS, state_from_packed
    n = 300
    em = create_model("flux_map", load_config(None).with_changes(**{"pads.count": n}))
    rng = np.random.default_rng(7)
    current = rng.uniform(-1.2, 1.2, n) * 1.5 * em.i_max
    pose = np.zeros((n, 6))
    gaps = np.r_[em.y_range[0] - 2e-5, em.y_range[0], em.y_range[1], 2 * em.y_range[1]]
    pose[:, 1] = np.r_[gaps, rng.uniform(-2e-5, 1.2e-2, n - gaps.size)]
    expected = em.evaluate_reference(current, pose)
    params, tables = em.packed()
    out = np.zeros((n, OUT_COLUMNS))
    flux_map_packed(current, pose, params, tables, np.zeros(n), out)
    got = state_from_packed(out)
    via_model = em.evaluate(current, pose)
    for name in ("flux_linkage_Wb", "incremental_inductance_H", "dflux_dpose", "force_N",
                 "moment_Nm", "energy_J", "coenergy_J"):
        reference = getattr(expected, name)
        np.testing.assert_allclose(getattr(got, name), reference, rtol=1e-10,
                                   atol=1e-12 * max(np.abs(reference).max(), 1.0), err_msg=name)
        np.testing.assert_array_equal(getattr(via_model, name), getattr(got, name))


def _every_pad(cfg):
    return cfg.with_changes(**{"simulation.group_identical_pads": False})


def test_identical_pads_are_integrated_once():
    """Ten identical pads in parallel: the grouped run (one entry of multiplicity 10, the
    default) and the run integrating every pad give the same test. Measured: detachment
    5e-8 s apart (so is the pull start: the end of the contact phase is ill-conditioned),
    peak current 1.1e-6, detachment load 2.4e-9, energy terms <= 2e-6 apart; the ammeter
    column 6.0e-5 of its peak, at the detachment, where the current moves ~1e5 A/s."""
    grouped = _runs("magnetic_circuit", 10)[1]
    every = simulate(_every_pad(_case("magnetic_circuit", 10)), method="compiled",
                     duration_s=DURATION_S)
    g, e = grouped.summary, every.summary
    assert g["integrator"]["distinct_pads"] == 1 and e["integrator"]["distinct_pads"] == 10
    assert g["peak_current_A"] == pytest.approx(e["peak_current_A"], rel=5e-6)
    assert abs(g["detachments"][0]["t_s"] - e["detachments"][0]["t_s"]) < 2e-7
    assert g["detachments"][0]["load_cell_N"] == pytest.approx(
        e["detachments"][0]["load_cell_N"], rel=1e-6)
    assert len(g["pad_detachments"]) == 10
    for term in ("supply_J", "resistive_loss_J", "magnetic_energy_J", "mechanical_work_J"):
        assert g["energy_balance"][term] == pytest.approx(e["energy_balance"][term], rel=1e-4)
    ts, te = grouped.timeseries, every.timeseries
    assert list(ts) == list(te)
    peak = np.abs(te["ammeter_current_A"]).max()
    assert np.abs(ts["ammeter_current_A"] - te["ammeter_current_A"]).max() < 2e-4 * peak
    # The ammeter reads all ten pads, each pad's columns are its group's.
    np.testing.assert_allclose(ts["ammeter_current_A"], 10 * ts["pad1_current_A"], rtol=1e-12)
    for k in range(2, 11):
        np.testing.assert_array_equal(ts[f"pad{k}_gap_m"], ts["pad1_gap_m"])


def test_pad_groups_follow_the_overrides():
    """A pad with its own resistance is its own group, the others one group; the result is
    the run integrating every pad, to the integrator's rounding-driven differences (measured:
    pad detachment times 1.6e-10 s, loads 3e-9; currents 1.3e-4 of their largest value, at
    the detachment; gaps 3.8e-7 of theirs)."""
    cfg = _case("magnetic_circuit", 5).with_changes(**{
        "pads.overrides": [{"pad": 3, "resistance_ohm": 5.0}]})
    grouped = simulate(cfg, method="compiled", duration_s=DURATION_S)
    every = simulate(_every_pad(cfg), method="compiled", duration_s=DURATION_S)
    assert grouped.summary["integrator"]["distinct_pads"] == 2
    assert every.summary["integrator"]["distinct_pads"] == 5
    by_pad = {d["pad"]: d for d in every.summary["pad_detachments"]}
    assert sorted(by_pad) == [1, 2, 3, 4, 5]
    for d in grouped.summary["pad_detachments"]:
        assert abs(d["t_s"] - by_pad[d["pad"]]["t_s"]) < 1e-8
        assert d["load_cell_N"] == pytest.approx(by_pad[d["pad"]]["load_cell_N"], rel=1e-7)
    ts, te = grouped.timeseries, every.timeseries
    for k in range(1, 6):
        for column, tolerance in ((f"pad{k}_current_A", 5e-4), (f"pad{k}_gap_m", 2e-6)):
            scale = np.abs(te[column]).max()
            assert np.abs(ts[column] - te[column]).max() < tolerance * scale, column
    assert not np.allclose(ts["pad3_current_A"], ts["pad1_current_A"], rtol=1e-3)
    for k in (2, 4, 5):
        np.testing.assert_array_equal(ts[f"pad{k}_current_A"], ts["pad1_current_A"])


@pytest.mark.parametrize("field", PER_PAD_FIELDS + ("last_contact",))
def test_pad_groups_split_on_every_per_pad_field(field):
    """Three equal pads are one group; a pad differing in any one per-pad field of the model
    (or in its last contact time) is a group of its own, and the groups' model takes the
    representatives' rows with their multiplicities."""
    rig = Rig(_case("magnetic_circuit", 3))
    model = model_tuple(rig, rig.compiled_em())
    y = rig.pack(rig.initial_state())[:rig.ode_size]
    atol = absolute_tolerances(rig)
    last_contact = np.full(3, np.nan)  # NaN (never) equal to NaN
    assert PadGroups(model, y, atol, 1e-5, last_contact).count == 1
    if field == "last_contact":
        last_contact = np.array([np.nan, 0.25, np.nan])
    else:
        values = getattr(model, field).copy()
        rows = values.reshape(3, -1)
        rows[1, -1] = (not rows[1, -1]) if values.dtype == np.bool_ else rows[1, -1] + 1.0
        model = model._replace(**{field: values})
    groups = PadGroups(model, y, atol, 1e-5, last_contact)
    assert groups.count == 2 and list(groups.group_of) == [0, 1, 0]
    reduced = Model(*groups.model(model))
    np.testing.assert_array_equal(reduced.multiplicity, [2.0, 1.0])
    for name in PER_PAD_FIELDS:
        np.testing.assert_array_equal(getattr(reduced, name), getattr(model, name)[[0, 1]])
        assert getattr(reduced, name).dtype == getattr(model, name).dtype
    for name in set(Model._fields) - set(PER_PAD_FIELDS) - {"multiplicity"}:
        np.testing.assert_array_equal(getattr(reduced, name), getattr(model, name))


def test_pads_in_different_states_are_not_grouped():
    """Equal parameters but one pad starting 0.1 mm higher: no grouping of it (its states
    differ by far more than GROUP_TOLERANCE of the error scale)."""
    cfg = _case("magnetic_circuit", 3)
    rig = Rig(cfg)
    state = rig.initial_state()
    state.mech.position_m[1, 1] += 1e-4
    result = simulate(cfg, method="compiled", duration_s=0.02, initial_state=state)
    assert result.summary["integrator"]["distinct_pads"] == 2
    assert not np.allclose(result.timeseries["pad2_gap_m"], result.timeseries["pad1_gap_m"])
    np.testing.assert_array_equal(result.timeseries["pad3_gap_m"], result.timeseries["pad1_gap_m"])


def test_pad_groups_carry_the_temperatures():
    """With winding heating the temperatures are states and output columns of the groups too
    (measured against every pad: 1.7e-10 K after 0.5 s)."""
    cfg = _case("magnetic_circuit", 4).with_changes(**{
        "pads.defaults.thermal.enabled": True,
        "pads.overrides": [{"pad": 2, "resistance_ohm": 5.0}]})
    grouped = simulate(cfg, method="compiled", duration_s=0.5)
    every = simulate(_every_pad(cfg), method="compiled", duration_s=0.5)
    assert grouped.summary["integrator"]["distinct_pads"] == 2
    ts, te = grouped.timeseries, every.timeseries
    for k in range(1, 5):
        column = f"pad{k}_temperature_C"
        assert ts[column][-1] > 20.02  # the windings heat
        assert np.abs(ts[column] - te[column]).max() < 1e-8, column
    assert ts["pad2_temperature_C"][-1] != ts["pad1_temperature_C"][-1]
    np.testing.assert_array_equal(ts["pad3_temperature_C"], ts["pad1_temperature_C"])
