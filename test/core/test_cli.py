"""The ``magbrake simulate`` command and the Python API behind it."""
import json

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
                                          "ammeter_resistance_ohm", "supply_resistance_ohm", "turns"}
    assert len(summary["detachments"]) == 2
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t_s", "supply_voltage_V", "ammeter_current_A", "load_cell_N", "gap_m"]
    assert {"pad2_current_A", "pad2_gap_m", "pad2_em_force_N", "pad2_contact_force_N"} <= set(header)
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    assert data.shape[1] == len(header) and np.all(np.isfinite(data))
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "detachments" in capsys.readouterr().out


def test_compare_overlays_models(tmp_path):
    out = tmp_path / "cmp"
    assert main(["simulate", "--pads", "1", "--compare", "literature,magnetic_circuit",
                 "--duration", "0.3", "--out", str(out), "--quiet"]) == 0
    assert (out / "compare.png").exists()
    both = json.loads((out / "compare.json").read_text())
    assert set(both) == {"literature", "magnetic_circuit"}


def test_bad_model_is_a_clear_error(tmp_path, capsys):
    assert main(["simulate", "--model", "nope", "--out", str(tmp_path), "--quiet"]) == 1
    assert "unknown electromagnetic model 'nope'" in capsys.readouterr().err


def test_help_mentions_units(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    assert "[s]" in capsys.readouterr().out
