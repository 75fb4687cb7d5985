"""magbrake validate: the simulation driven by a recording, compared with it."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from rosbags.rosbag2 import StoragePlugin

from bridge_helpers import slice_bag, write_other_tool_bag
from magbrake_sim.cli import main
from rig_bridge.csv_import import ColumnMap, CsvMapping, import_csv
from rig_bridge.errors import BagExistsError, ValidationError
from rig_bridge.synth import NOISE, synthesise
from rig_bridge.validation import validate

REFERENCE_BAG = Path(__file__).resolve().parents[2] / "config" / "reference_bag" / "detachment_synthetic"
# The generating model, driven like the bag was made, must come back to within the noise:
CURRENT_RMSE_IN_NOISE = 2.0  # [1] RMSE / ammeter noise sigma (the tail of the peaks adds some)
PEAK_TIME_SAMPLES = 2  # [samples] peak time error allowed at the acquisition rate
RATE_HZ = 500.0  # [Hz] of the freshly synthesised bag (half the rig's rate: faster tests)


@pytest.fixture(scope="module")
def fresh_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("synth") / "bag"
    meta = synthesise(path, model="magnetic_circuit", rate_hz=RATE_HZ, seed=7)
    return path, meta


def test_generating_model_is_recovered_within_the_noise(fresh_bag, tmp_path) -> None:
    path, meta = fresh_bag
    metrics = validate(path, ["magnetic_circuit"], tmp_path / "out", drive="sequence", plots=False)
    assert metrics["synthetic"] is True and metrics["drive"] == "sequence"
    assert len(metrics["measured_detachments_s"]) == len(meta["detachments_s"]) == 2
    m = metrics["models"]["magnetic_circuit"]
    assert m["status"] == "ok"
    cur = m["channels"]["ammeter_current"]
    assert cur["rmse"] < CURRENT_RMSE_IN_NOISE * NOISE["ammeter_current_A"]
    assert cur["correlation"] > 0.999
    for det in m["detachments"]:
        assert det["current"]["window_rmse"] < CURRENT_RMSE_IN_NOISE * NOISE["ammeter_current_A"]
        assert abs(det["current"]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / RATE_HZ
        assert abs(det["force"]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / RATE_HZ
    on_disk = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert on_disk["models"]["magnetic_circuit"]["channels"]["ammeter_current"]["samples"] > 0


def test_reference_bag_report_metrics_and_plots(tmp_path, capsys) -> None:
    out = tmp_path / "validation"
    rc = main(["validate", "--bag", str(REFERENCE_BAG), "--models", "magnetic_circuit,literature",
               "--out", str(out)])
    assert rc == 0
    assert "magnetic_circuit: ammeter current RMSE" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [
        "detachment_1.png", "detachment_2.png", "metrics.json", "overview.png", "report.md"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["synthetic"] is True and metrics["drive"] == "commands"
    models = metrics["models"]
    assert {m["status"] for m in models.values()} == {"ok"}
    channels = set(models["literature"]["channels"])
    assert {"ammeter_current", "supply_voltage", "load_cell_force_pad1", "gap_pad1"} <= channels
    # The literature model holds (almost) nothing at contact: its pads leave at once.
    assert (models["literature"]["channels"]["ammeter_current"]["rmse"]
            > models["magnetic_circuit"]["channels"]["ammeter_current"]["rmse"])
    report = (out / "report.md").read_text()
    assert "**Synthetic recording**" in report and "![detachment_1.png](detachment_1.png)" in report


def test_unknown_model_is_listed(tmp_path) -> None:
    with pytest.raises(ValidationError, match=r"unknown model foo; available: literature, lumped"):
        validate(REFERENCE_BAG, ["foo"], tmp_path / "out")


def test_existing_output_is_not_overwritten(tmp_path) -> None:
    (tmp_path / "out").mkdir()
    with pytest.raises(BagExistsError, match=r"out exists already, not overwriting"):
        validate(REFERENCE_BAG, ["literature"], tmp_path / "out")


def test_bag_without_readings(tmp_path, store) -> None:
    bag = write_other_tool_bag(tmp_path / "chat", store, storage=StoragePlugin.MCAP)
    with pytest.raises(ValidationError, match=r"chat: no /magbrake/instruments/readings topic"):
        validate(bag, ["literature"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_commands_drive_needs_actuator_commands(tmp_path) -> None:
    csv = tmp_path / "acq.csv"
    csv.write_text("t,I,U\n0,0,24\n0.001,1,24\n0.002,2,24\n")
    mapping = CsvMapping(time_column="t", pads=10, fields={
        "ammeter_current_a": ColumnMap(["I"], "A"), "supply_voltage_v": ColumnMap(["U"], "V")})
    import_csv(csv, tmp_path / "bag", mapping)
    with pytest.raises(ValidationError, match=r"bag: drive 'commands' needs actuator commands"):
        validate(tmp_path / "bag", ["literature"], tmp_path / "out", drive="commands")


def test_preroll_starts_a_steady_recording_in_steady_state(tmp_path) -> None:
    """A recording that starts energised (here: the reference bag from 0.1 s on): without a
    pre-roll the simulated current rises from zero; with it the first window fits."""
    from rig_bridge.reader import open_bag

    with open_bag(REFERENCE_BAG) as bag:
        start_ns = bag.start_ns + 100_000_000
    sliced = slice_bag(REFERENCE_BAG, tmp_path / "steady", start_ns)
    cold = validate(sliced, ["magnetic_circuit"], tmp_path / "cold", plots=False)
    warm = validate(sliced, ["magnetic_circuit"], tmp_path / "warm", plots=False, preroll_s=0.3)
    first = [m["models"]["magnetic_circuit"]["detachments"][0]["current"]["window_rmse"]
             for m in (cold, warm)]
    assert warm["preroll_s"] == 0.3
    assert first[1] < 0.25 * first[0]
    assert first[1] < 1.0  # [A] a steady start reproduces the first detachment window


def test_preroll_needs_the_commands_drive(tmp_path) -> None:
    with pytest.raises(ValidationError, match=r"--preroll needs the commands drive"):
        validate(REFERENCE_BAG, ["literature"], tmp_path / "out", drive="sequence", preroll_s=0.1)
