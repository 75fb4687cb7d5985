"""Electromagnetic models: virtual work, reciprocity, analytic limits, the literature model's
documented inconsistency, table interpolation."""
import numpy as np
import pytest

from magbrake_sim.em import create_model
from magbrake_sim.em.analytic import TableModel
from magbrake_sim.em.magnetic_circuit import MagneticCircuitModel
from magbrake_sim.materials import MU0, BHCurve

FD_STEP = {"current": 1e-5, "y": 1e-8, "angle": 1e-7}
VIRTUAL_WORK_TOLERANCE = 1e-5  # relative, central differences

CASES = [  # (current A, gap m, roll α rad, pitch γ rad)
    (4.17, 0.0, 0.0, 0.0), (4.17, 2e-4, 0.0, 0.0), (10.0, 1e-3, 2e-3, -3e-3),
    (1.0, 5e-3, -1e-3, 1e-3), (30.0, 5e-5, 0.0, 1e-3),
]


def _models(cfg):
    n = len(CASES)
    cfg = cfg.with_changes(**{"pads.count": n})
    return cfg, {name: create_model(name, cfg) for name in
                 ("literature", "lumped", "table", "magnetic_circuit", "flux_map")}


def _inputs():
    i = np.array([c[0] for c in CASES])
    pose = np.zeros((len(CASES), 6))
    pose[:, 1] = [c[1] for c in CASES]
    pose[:, 3] = [c[2] for c in CASES]
    pose[:, 5] = [c[3] for c in CASES]
    return i, pose


@pytest.mark.parametrize("name", ["lumped", "table", "magnetic_circuit", "flux_map"])
def test_force_is_virtual_work_of_coenergy(default_cfg, name):
    """F = ∂W'/∂x (gap, roll, pitch) and ψ = ∂W'/∂i by central differences, reciprocity
    ∂F/∂i = ∂ψ/∂x, W + W' = i ψ (flux_map: the normal problem, no moments)."""
    _, models = _models(default_cfg)
    model = models[name]
    i, pose = _inputs()
    state = model.evaluate(i, pose)
    for q, h in ((1, FD_STEP["y"]), (3, FD_STEP["angle"]), (5, FD_STEP["angle"])):
        plus, minus = pose.copy(), pose.copy()
        plus[:, q] += h
        minus[:, q] -= h
        dw = (model.evaluate(i, plus).coenergy_J - model.evaluate(i, minus).coenergy_J) / (2 * h)
        scale = np.abs(state.generalized_force[:, q]).max() + 1e-12
        roundoff = 10 * np.finfo(float).eps * np.abs(state.coenergy_J).max() / h
        np.testing.assert_allclose(state.generalized_force[:, q], dw,
                                   atol=max(VIRTUAL_WORK_TOLERANCE * scale, roundoff))
        # Reciprocity: ∂F/∂i = ∂ψ/∂q.
        h_i = FD_STEP["current"]
        df_di = (model.evaluate(i + h_i, pose).generalized_force[:, q]
                 - model.evaluate(i - h_i, pose).generalized_force[:, q]) / (2 * h_i)
        np.testing.assert_allclose(state.dflux_dpose[:, q], df_di, rtol=1e-4,
                                   atol=1e-6 * (np.abs(df_di).max() + 1e-12))
    # ψ = ∂W'/∂i and ∂ψ/∂i by finite differences; W + W' = i ψ.
    h_i = FD_STEP["current"]
    plus, minus = model.evaluate(i + h_i, pose), model.evaluate(i - h_i, pose)
    np.testing.assert_allclose(state.flux_linkage_Wb,
                               (plus.coenergy_J - minus.coenergy_J) / (2 * h_i), rtol=1e-6)
    np.testing.assert_allclose(state.incremental_inductance_H,
                               (plus.flux_linkage_Wb - minus.flux_linkage_Wb) / (2 * h_i),
                               rtol=1e-5)
    np.testing.assert_allclose(state.energy_J + state.coenergy_J, i * state.flux_linkage_Wb,
                               rtol=1e-10)


def test_literature_force_is_eq19_not_virtual_work(default_cfg):
    """Eq 19 as printed is 2/μr times ½ L_id' i²: the paper's own inconsistency, kept."""
    _, models = _models(default_cfg)
    model = models["literature"]
    i, pose = _inputs()
    state = model.evaluate(i, pose)
    h = FD_STEP["y"]
    plus, minus = pose.copy(), pose.copy()
    plus[:, 1] += h
    minus[:, 1] -= h
    dw = (model.evaluate(i, plus).coenergy_J - model.evaluate(i, minus).coenergy_J) / (2 * h)
    np.testing.assert_allclose(state.force_N[:, 1], dw * 2 / 100.0, rtol=1e-6)
    # And Eq 19 itself, with Table 2's values.
    expected = -MU0 * 95**2 * 0.0037 * i**2 / (0.385 + pose[:, 1]) ** 2
    np.testing.assert_allclose(state.force_N[:, 1], expected, rtol=1e-12)
    assert model.energy_consistent is False


def test_literature_and_lumped_inductance_eqs_18_15(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 4})
    models = {name: create_model(name, cfg) for name in ("literature", "lumped")}
    y = np.array([0.0, 0.01, 0.1, 0.35])
    l18, _ = models["literature"].inductance(y)
    l15, dl15 = models["lumped"].inductance(y)
    numerator = MU0 * 100 * 95**2 * 0.0037
    np.testing.assert_allclose(l18, numerator / (0.385 + y), rtol=1e-12)
    np.testing.assert_allclose(l15, numerator / (0.385 + 0.35 * (y / 0.35) ** 3.5), rtol=1e-12)
    assert l15[-1] == pytest.approx(l18[-1])  # Eq 15 meets Eq 18 at y = y2
    assert dl15[0] == 0.0  # α > 1: no holding force at contact (the paper's Eq 16)


def test_table_model_interpolation_and_extrapolation(tmp_path):
    path = tmp_path / "l.csv"
    gaps = np.array([0.0, 1e-3, 2e-3, 5e-3, 1e-2])
    values = 0.1 / (1 + gaps / 1e-3)
    np.savetxt(path, np.c_[gaps, values], delimiter=",", header="gap_m,inductance_H", comments="")
    model = TableModel(gaps.size, file=path)
    inductance, dl = model.inductance(gaps)
    np.testing.assert_allclose(inductance, values, rtol=1e-12)  # passes through the table
    # C1: the derivative is continuous across a node.
    one = TableModel(1, file=path)
    left = one.inductance(np.array([1e-3 - 1e-9]))[1][0]
    right = one.inductance(np.array([1e-3 + 1e-9]))[1][0]
    assert left == pytest.approx(right, rel=1e-4)
    # Extrapolation: linear below the first gap, constant above the last.
    below = one.inductance(np.array([-1e-5]))
    assert below[0][0] == pytest.approx(values[0] - 1e-5 * below[1][0], rel=1e-12)
    above = one.inductance(np.array([0.05]))
    assert above[0][0] == pytest.approx(values[-1]) and above[1][0] == 0.0


def _linear_circuit(mu_r: float, leakage: float, pads: int = 1) -> MagneticCircuitModel:
    """A magnetic circuit with linear iron (μr), no fringing."""
    h = np.array([0.0, 5e5, 1e6])  # linear up to B = μ0 μr 1e6 A/m, far past the test
    linear = BHCurve.from_points(h, MU0 * mu_r * h)
    return MagneticCircuitModel(pads, turns=95, residual_gap_m=1e-5, pole_length_m=0.1,
                                pole_width_m=0.03, pole_offset_m=0.02, fringing_factor=0.0,
                                core_length_m=0.4, core_area_m2=0.003, rail_length_m=0.05,
                                rail_area_m2=0.003, leakage_permeance_H=leakage, core_bh=linear,
                                rail_bh=linear)


def test_magnetic_circuit_linear_limit_matches_reluctance_formula():
    """Linear iron: L = N² / (R_iron + R_rail + 2 g/(μ0 A)) with negligible leakage; the
    force is −Φ² / (μ0 A) (two pole faces)."""
    model = _linear_circuit(mu_r=5000.0, leakage=1e-14)
    gap = 1e-4
    pose = np.zeros((1, 6))
    pose[0, 1] = gap
    s = model.evaluate([2.0], pose)
    g = 1e-5 + gap
    reluctance = 0.4 / (MU0 * 5000 * 0.003) + 0.05 / (MU0 * 5000 * 0.003) + 2 * g / (MU0 * 0.003)
    inductance = 95**2 / reluctance
    assert s.flux_linkage_Wb[0] / 2.0 == pytest.approx(inductance, rel=1e-6)
    flux = 95 * 2.0 / reluctance
    assert s.force_N[0, 1] == pytest.approx(-flux**2 / (MU0 * 0.003), rel=1e-6)
    assert s.energy_J[0] == pytest.approx(0.5 * inductance * 4.0, rel=1e-6)


def test_magnetic_circuit_saturates_and_holds_at_contact(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 1})
    model = create_model("magnetic_circuit", cfg)
    pose = np.zeros((1, 6))
    forces = [-model.evaluate([i], pose).force_N[0, 1] for i in (1.0, 4.17, 20.0, 100.0, 200.0)]
    assert all(b > a for a, b in zip(forces[:-1], forces[1:], strict=True))  # monotone in current
    gains = np.diff(forces) / np.diff([1.0, 4.17, 20.0, 100.0, 200.0])
    assert gains[-1] < 0.1 * gains[0]  # saturation: force per ampere collapses
    # At contact the force is finite and bounded by the saturation flux density of the
    # gap faces: F <= 2 A B²/(2 μ0) with B at 2.3 T (the end of the M-19 table).
    assert forces[1] > 1000.0
    assert forces[-1] < 2 * 0.0037 * 2.3**2 / (2 * MU0) * 1.3


def test_a_registered_model_is_listed_and_runs(default_cfg):
    """register_model adds to model_names() and to the live MODEL_NAMES view that validation
    and the nodes' help text read, and simulate builds it by name."""
    from magbrake_sim import simulate
    from magbrake_sim.em import MODEL_NAMES, model_names, register_model
    from magbrake_sim.em.registry import _FACTORIES

    before = model_names()
    assert "lumped_again" not in MODEL_NAMES
    register_model("lumped_again", lambda cfg: create_model("lumped", cfg))
    try:
        assert model_names() == (*before, "lumped_again")
        assert "lumped_again" in MODEL_NAMES and tuple(MODEL_NAMES) == model_names()
        assert len(MODEL_NAMES) == len(before) + 1 and MODEL_NAMES[-1] == "lumped_again"
        cfg = default_cfg.with_changes(**{"pads.count": 1})
        result = simulate(cfg, model="lumped_again", duration_s=0.01)
        assert result.summary["model"] == "lumped"
    finally:
        del _FACTORIES["lumped_again"]
    assert "lumped_again" not in MODEL_NAMES
