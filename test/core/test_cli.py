"""The ``magbrake simulate`` command and the Python API behind it."""
import json
import re

import numpy as np
import pytest

from magbrake_sim.cli import main

REQUIRED_SUMMARY = ["model", "pads", "parameters", "sim_time_s", "wall_time_s", "time_ratio",
                    "steady_current_A", "peak_current_A", "t_peak_current_s", "detachments",
                    "peak_load_cell_N"]


def test_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--pads", "2", "--model", "magnetic_circuit", "--out", str(out),
                 "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in REQUIRED_SUMMARY:
        assert key in summary, key
    assert set(summary["parameters"]) >= {"supply_voltage_V", "pad_resistance_ohm",
                                          "ammeter_resistance_ohm", "supply_resistance_ohm",
                                          "turns"}
    assert len(summary["detachments"]) == 2
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t_s", "supply_voltage_V", "ammeter_current_A", "load_cell_N", "gap_m"]
    assert {"pad2_current_A", "pad2_gap_m", "pad2_em_force_N",
            "pad2_contact_force_N"} <= set(header)
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == len(header) and np.all(np.isfinite(data))
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "detachments" in capsys.readouterr().out
    assert summary["method"] == "compiled" and "method_fallback" not in summary  # auto


def test_fallback_to_stiff_is_reported(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--pads", "1", "--model", "literature", "--duration", "0.05",
                 "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "stiff"
    assert "'literature' has none" in summary["method_fallback"]
    assert f"(auto: {summary['method_fallback']})" in capsys.readouterr().out


def _line_pixels(image: np.ndarray, colour: str) -> int:
    """Pixels of ``image`` (RGB(A) floats) within 0.02 of a matplotlib colour."""
    from matplotlib.colors import to_rgb
    return int(np.all(np.abs(image[..., :3] - np.array(to_rgb(colour))) < 0.02, axis=-1).sum())


def test_compare_overlays_models(tmp_path):
    """--compare runs each model into OUT/<model>/, collects their summaries in compare.json
    and draws one line per model (matplotlib's first two colours) in compare.png."""
    import matplotlib.image

    out = tmp_path / "cmp"
    assert main(["simulate", "--pads", "1", "--compare", "literature,magnetic_circuit",
                 "--duration", "0.3", "--out", str(out), "--quiet"]) == 0
    both = json.loads((out / "compare.json").read_text())
    assert list(both) == ["literature", "magnetic_circuit"]
    for model, summary in both.items():
        assert summary == json.loads((out / model / "summary.json").read_text())
        assert summary["model"] == model and summary["sim_time_s"] == pytest.approx(0.3)
    # Different physics, so the overlay shows two different runs: the literature model holds
    # nothing (Eq 19 with Table 2), the magnetic circuit kilonewtons.
    held = [both[m]["detachments"][0]["load_cell_N"] for m in both]
    assert held[1] > 10 * held[0]
    image = matplotlib.image.imread(out / "compare.png")
    assert image.shape[:2] == (880, 990)  # figsize (9, 8) at 110 dpi
    assert _line_pixels(image, "C0") > 500 and _line_pixels(image, "C1") > 500


def test_bad_model_is_a_clear_error(tmp_path, capsys):
    assert main(["simulate", "--model", "nope", "--out", str(tmp_path), "--quiet"]) == 1
    assert "unknown electromagnetic model 'nope'" in capsys.readouterr().err


def _option_parsers():
    """(name, parser) of ``magbrake simulate``, ``fem solve`` and ``fem table``."""
    import argparse

    from magbrake_sim.cli import build_parser

    def subparsers(parser):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                return action.choices
        return {}

    top = subparsers(build_parser())
    fem = subparsers(top["fem"])
    return [("simulate", top["simulate"]), ("fem solve", fem["solve"]),
            ("fem table", fem["table"])]


UNIT = re.compile(r"\[(s|A|V|m|N|Hz|K|W|J)\]")


def test_every_numeric_option_states_its_unit():
    """README: every option of the core and FEM commands with a physical value says its unit."""
    checked = 0
    for name, parser in _option_parsers():
        for action in parser._actions:
            if action.type is float:
                assert UNIT.search(action.help or ""), f"{name} {action.option_strings}"
                checked += 1
    assert checked >= 3  # --duration, --current, --reference-current


def test_help_says_what_the_methods_and_models_are(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--duration S simulated time [s]" in text
    from magbrake_sim.em import model_names
    assert f"electromagnetic model: {', '.join(model_names())}" in text
    # The speed of compiled is a measured figure: the help points to it instead of stating it.
    assert "benchmarks/results_core.md" in text
    assert not re.search(r"\d\s*(x|×)\s*faster", text)
