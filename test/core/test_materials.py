"""B-H curves: reading a CSV with comment lines, the two continuations beyond the table
against their analytic forms."""
import numpy as np
import pytest

from magbrake_sim.errors import ConfigError
from magbrake_sim.materials import MU0, BHCurve

H_A_PER_M = np.array([0.0, 100.0, 300.0, 1000.0, 5000.0, 20000.0])
B_T = np.array([0.0, 0.8, 1.3, 1.5, 1.65, 1.75])
ANALYTIC_RTOL = 1e-12  # the continuations are evaluated in closed form


def _write(path, header_comments=(), row_comment_after=None):
    lines = list(header_comments) + ["H_A_per_m,B_T"]
    for k, (h, b) in enumerate(zip(H_A_PER_M, B_T, strict=True)):
        lines.append(f"{h},{b}")
        if k == row_comment_after:
            lines += ["# a remark between rows", ""]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_comment_lines_before_the_header_and_between_rows(tmp_path):
    plain = BHCurve.from_csv(_write(tmp_path / "plain.csv"))
    commented = BHCurve.from_csv(_write(tmp_path / "commented.csv",
                                        ["# M-19 from a data sheet", "#  units: A/m, T", ""],
                                        row_comment_after=2))
    np.testing.assert_array_equal(commented.nodes_b, plain.nodes_b)
    np.testing.assert_array_equal(commented.nodes_h, plain.nodes_h)
    np.testing.assert_array_equal(commented.slopes, plain.slopes)


def test_errors_name_the_file_line_after_comments(tmp_path):
    path = _write(tmp_path / "bad.csv", ["# one comment", "# two"], row_comment_after=1)
    text = path.read_text().replace("1000.0,1.5", "1000.0,1.2")  # B falls at file line 9
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"bad\.csv: line 9: expected B_T strictly increasing"):
        BHCurve.from_csv(path)
    only_comments = tmp_path / "empty.csv"
    only_comments.write_text("# nothing here\n\n")
    with pytest.raises(ConfigError, match="empty.csv: expected a header line"):
        BHCurve.from_csv(only_comments)


def test_mu0_extension_is_the_default_and_holds_the_last_polarization():
    curve = BHCurve.from_points(H_A_PER_M, B_T)
    assert curve.nodes_b[-1] == B_T[-1]  # no node added
    b = np.array([1.8, 2.5, 4.0])
    h, dh, w = curve.evaluate(b)
    h_n, b_n = H_A_PER_M[-1], B_T[-1]
    np.testing.assert_allclose(h, h_n + (b - b_n) / MU0, rtol=ANALYTIC_RTOL)  # B = B_n + μ0 ΔH
    np.testing.assert_allclose(dh, 1.0 / MU0, rtol=ANALYTIC_RTOL)
    w_n = curve.energy_at_nodes[-1]
    np.testing.assert_allclose(w, w_n + h_n * (b - b_n) + (b - b_n) ** 2 / (2 * MU0),
                               rtol=ANALYTIC_RTOL)


def test_saturation_extension_reaches_mu0_h_plus_bs():
    bs = 1.95  # above the last point's polarization 1.75 - μ0 20000 = 1.725 T
    curve = BHCurve.from_points(H_A_PER_M, B_T, extension="saturation",
                                saturation_polarization_T=bs)
    np.testing.assert_array_equal(curve.nodes_b[:-1], B_T)  # the table's points kept
    b_join, h_join = curve.nodes_b[-1], curve.nodes_h[-1]
    assert b_join == pytest.approx(MU0 * h_join + bs, rel=ANALYTIC_RTOL)
    b = b_join + np.array([1e-3, 0.5, 2.0])
    h, dh, w = curve.evaluate(b)
    np.testing.assert_allclose(h, (b - bs) / MU0, rtol=ANALYTIC_RTOL)  # B = μ0 H + B_s
    np.testing.assert_allclose(dh, 1.0 / MU0, rtol=ANALYTIC_RTOL)
    w_join = curve.energy_at_nodes[-1]
    np.testing.assert_allclose(w, w_join + ((b - bs) ** 2 - (b_join - bs) ** 2) / (2 * MU0),
                               rtol=ANALYTIC_RTOL)
    # Between the table's end and the asymptote: monotone, above the mu0 continuation's B.
    between = np.linspace(B_T[-1], b_join, 50)
    h_between = curve.evaluate(between)[0]
    assert np.all(np.diff(h_between) > 0)
    mu0_curve = BHCurve.from_points(H_A_PER_M, B_T)
    assert np.all(h_between[1:] < mu0_curve.evaluate(between)[0][1:])
    # Odd in B, as the table part.
    np.testing.assert_allclose(curve.evaluate(-b)[0], -h, rtol=ANALYTIC_RTOL)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"extension": "saturation"}, "needs a finite saturation polarization"),
    ({"extension": "saturation", "saturation_polarization_T": 1.7}, "above the last point"),
    ({"extension": "linear"}, "expected extension one of mu0, saturation"),
    ({"saturation_polarization_T": 2.0}, "used by extension 'saturation' only"),
])
def test_extension_options_checked(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        BHCurve.from_points(H_A_PER_M, B_T, where="core.csv", **kwargs)


def test_configured_extension_reaches_the_magnetic_circuit(default_cfg):
    from magbrake_sim.em import create_model
    key = "electromagnetic.magnetic_circuit"
    cfg = default_cfg.with_changes(**{f"{key}.bh_extension": "saturation",
                                      f"{key}.core_saturation_polarization_T": 2.1,
                                      f"{key}.rail_saturation_polarization_T": 2.2})
    model = create_model("magnetic_circuit", cfg)
    for curve, bs in ((model.core_bh, 2.1), (model.rail_bh, 2.2)):
        assert curve.nodes_b[-1] == pytest.approx(MU0 * curve.nodes_h[-1] + bs)
    with pytest.raises(ConfigError, match="bh_extension 'saturation' needs"):
        default_cfg.with_changes(**{f"{key}.bh_extension": "saturation"})
