"""magbrake validate: the simulation driven by a recording, compared with it."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from rosbags.rosbag2 import StoragePlugin

from bridge_helpers import READINGS, readings, slice_bag, write_other_tool_bag
from rig_bridge.csv_import import ColumnMap, CsvMapping, import_csv
from rig_bridge.errors import BagExistsError, ValidationError
from rig_bridge.reader import open_bag
from rig_bridge.synth import synthesise
from rig_bridge.topics import SUPPLY_COMMAND
from rig_bridge.validation import validate
from rig_bridge.writer import BagWriter

REFERENCE_BAG = (Path(__file__).resolve().parents[2] / "config" / "reference_bag"
                 / "detachment_synthetic")
# The generating model, driven like the bag was made, must come back to within the noise:
CURRENT_RMSE_IN_NOISE = 2.0  # [1] RMSE / ammeter noise sigma (quantisation, sampled peaks)
NOISY_DRIVE_RMSE_IN_NOISE = 3.0  # [1] the same, driven by a measured voltage, pull start fitted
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
    sigma_A = meta["noise_sigma"]["ammeter_current_A"]
    assert cur["rmse"] < CURRENT_RMSE_IN_NOISE * sigma_A
    assert cur["correlation"] > 0.999
    for det in m["detachments"]:
        assert det["current"]["window_rmse"] < CURRENT_RMSE_IN_NOISE * sigma_A
        assert abs(det["current"]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / RATE_HZ
        assert abs(det["force"]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / RATE_HZ
    on_disk = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert on_disk["models"]["magnetic_circuit"]["channels"]["ammeter_current"]["samples"] > 0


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
    """A recording that starts energised (here: the reference bag from 0.1 s on, replayed by
    its commands): without a pre-roll the simulated current rises from zero; with it the run
    starts steady. Compared up to the first detachment: after it the open-loop replay of the
    lift's servo force does not hold a pad on the recorded path (see validation.run)."""
    import numpy as np

    from magbrake_sim.config import load_config
    from rig_bridge.validation import load_recording
    from rig_bridge.validation.run import _simulate_model, run_config

    with open_bag(REFERENCE_BAG) as bag:
        start_ns = bag.start_ns + 100_000_000
    rec = load_recording(slice_bag(REFERENCE_BAG, tmp_path / "steady", start_ns))
    before = rec.t_s < 0.08  # [s] the first detachment is 0.094 s into the slice
    cfg = run_config(load_config(None))
    rmse = []
    for preroll_s in (0.0, 0.3):
        sim, _, _ = _simulate_model(rec, "magnetic_circuit", cfg, "commands", False, preroll_s)
        current = np.interp(rec.t_s[before], sim["t_s"], sim["ammeter_current_A"])
        rmse.append(float(np.sqrt(np.mean((current - rec.ammeter_current_A[before]) ** 2))))
    assert rmse[1] < 0.05 * rmse[0]
    assert rmse[1] < 0.1  # [A] a steady start: the settled current is the recorded one
    warm = validate(rec.path, ["magnetic_circuit"], tmp_path / "warm", plots=False,
                    drive="commands", preroll_s=0.3)
    assert warm["preroll_s"] == 0.3 and warm["models"]["magnetic_circuit"]["status"] == "ok"


def test_preroll_needs_the_commands_drive(tmp_path) -> None:
    with pytest.raises(ValidationError, match=r"--preroll needs the commands drive"):
        validate(REFERENCE_BAG, ["literature"], tmp_path / "out", drive="sequence", preroll_s=0.1)


def _readings_only(src, dst):
    """The readings of ``src`` alone, as an acquisition export gives them: no commands, no
    sequence status (so the measured, noisy supply voltage drives the circuit)."""
    with open_bag(src) as bag, BagWriter(dst, typestore=bag.typestore,
                                         custom_data=bag.custom_data) as out:
        conn = next(c for c in bag.connections if c.topic == READINGS)
        out.add_topic(conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=conn.digest)
        for c, t_ns, raw in bag.messages(topics=[READINGS]):
            out.write(c.topic, t_ns, raw)
    return dst


def test_noisy_recording_without_phase_marks_validates_its_model(fresh_bag, tmp_path) -> None:
    """Driven by the measured (noisy) supply voltage, the emulated sequence starts its pull
    when the recording's load cell does, not when its steady-current criterion reads noise,
    and the detachment windows (the paper's comparison) come back within the noise. The
    whole-recording RMSE is not bounded here: the model's landings (end of the lower phase)
    jump by tens of microseconds for a supply voltage ten parts per million off."""
    path, meta = fresh_bag
    bag = _readings_only(path, tmp_path / "acq")
    metrics = validate(bag, ["magnetic_circuit"], tmp_path / "out", plots=False)
    assert metrics["drive"] == "sequence"
    assert metrics["pull_start"]["source"] == "load cell ramp, pad 1"
    generated = [p["t_s"] for p in meta["phases"] if p["phase"] == "pull"][0]
    assert abs(metrics["pull_start"]["t_s"] - generated) < 0.05 / RATE_HZ
    m = metrics["models"]["magnetic_circuit"]
    sigma_A = meta["noise_sigma"]["ammeter_current_A"]
    assert m["channels"]["ammeter_current"]["correlation"] > 0.99
    for det in m["detachments"]:
        assert abs(det["current"]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / RATE_HZ
        assert abs(det["force"]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / RATE_HZ
        # the pull start estimated from the noisy ramp to microseconds adds some on the flanks
        assert det["current"]["window_rmse"] < NOISY_DRIVE_RMSE_IN_NOISE * sigma_A


def test_detachments_use_the_configured_detachment_gap(fresh_bag, tmp_path) -> None:
    path, _ = fresh_bag
    config = tmp_path / "rig.yaml"
    config.write_text("sequence:\n  detachment_gap_m: 0.004\n")  # not the default 5e-4 m
    default = validate(path, ["literature"], tmp_path / "default", plots=False)
    wide = validate(path, ["literature"], tmp_path / "wide", config=config, plots=False)
    assert default["detachment_gap_m"] == 5e-4 and wide["detachment_gap_m"] == 0.004
    # the pad passes 4 mm later than 0.5 mm on its way up to the lift height
    later = [w - d for w, d in zip(wide["measured_detachments_s"],
                                   default["measured_detachments_s"], strict=True)]
    assert len(later) == 2 and all(0.005 < dt < 0.1 for dt in later)


def test_readings_topic_without_readable_messages_says_so(tmp_path, store) -> None:
    bag = tmp_path / "empty_readings"
    T = store.types
    with BagWriter(bag, typestore=store) as out:
        out.add_topic(READINGS, "magbrake_msgs/msg/InstrumentReadings")
        out.add_topic(SUPPLY_COMMAND.name, SUPPLY_COMMAND.type)
        out.write_message(SUPPLY_COMMAND.name, 1000, T[SUPPLY_COMMAND.type](
            header=readings(store, 0, 1000).header, supply_voltage_v=24.0))
    with pytest.raises(ValidationError, match=r"empty_readings: /magbrake/instruments/readings: "
                                              r"no readable messages"):
        validate(bag, ["literature"], tmp_path / "out")
