"""The shipped reference bag is a faithful recording of its generating model: with the default
drive, ``magbrake validate`` reproduces that model to the instruments' noise, and the report
overlays measured and simulated current and load-cell force around each detachment."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from magbrake_sim.cli import main
from magbrake_sim.nodes import instruments
from rig_bridge.reader import open_bag

REFERENCE_BAG = (Path(__file__).resolve().parents[2] / "config" / "reference_bag"
                 / "detachment_synthetic")
# RMSE of the generating model over the noise sigma: white noise alone gives 1; the bound
# leaves room for quantisation and the sampling of the detachment peaks, nothing more.
RMSE_IN_NOISE = 1.5
MIN_CORRELATION = 0.99
PEAK_TIME_SAMPLES = 1  # [samples] at the acquisition rate


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "validation"
    rc = main(["validate", "--bag", str(REFERENCE_BAG), "--models",
               "magnetic_circuit,literature", "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "metrics.json").read_text())


def _sigma(metrics: dict) -> dict[str, float]:
    specs = instruments.specs_from_json(metrics["custom_data"]["instruments"])
    return {s.name: s.noise_std for s in specs}


def test_the_bag_holds_what_the_rig_graph_publishes() -> None:
    with open_bag(REFERENCE_BAG) as bag:
        topics = {t.name: t.count for t in bag.topics()}
        custom = bag.custom_data
    assert set(topics) == {"/magbrake/instruments/readings", "/magbrake/command/actuator_force",
                           "/magbrake/command/supply_voltage", "/magbrake/sequence/status"}
    assert topics["/magbrake/command/actuator_force"] == topics["/magbrake/instruments/readings"]
    assert custom["synthetic"] == "true" and custom["time_base"] == "sim_time"
    # the rig_sensors node's instrument model, parameters included
    assert instruments.specs_from_json(custom["instruments"]) == list(instruments.DEFAULT_CHANNELS)


def test_default_drive_reproduces_the_generating_model_to_the_noise(reference) -> None:
    _, metrics = reference
    assert metrics["custom_data"]["model"] == "magnetic_circuit"
    assert metrics["drive"] == "sequence"  # the bag recorded the rig's own test sequence
    assert metrics["time_base"] == "header stamps"
    assert metrics["pull_start"]["source"] == "sequence status topic"
    sigma = _sigma(metrics)
    rate_hz = float(metrics["custom_data"]["rate_hz"])
    model = metrics["models"]["magnetic_circuit"]
    cur = model["channels"]["ammeter_current"]
    force = model["channels"]["load_cell_force_pad1"]
    assert cur["rmse"] < RMSE_IN_NOISE * sigma["ammeter"]
    assert force["rmse"] < RMSE_IN_NOISE * sigma["load_cell"]
    assert cur["correlation"] > MIN_CORRELATION and force["correlation"] > MIN_CORRELATION
    assert model["channels"]["gap_pad1"]["rmse"] < RMSE_IN_NOISE * sigma["displacement"]
    assert len(model["detachments"]) == 2
    for det in model["detachments"]:
        assert det["current"]["window_rmse"] < RMSE_IN_NOISE * sigma["ammeter"]
        assert det["force"]["window_rmse"] < RMSE_IN_NOISE * sigma["load_cell"]
        for q in ("current", "force"):
            assert abs(det[q]["peak_time_error_s"]) <= PEAK_TIME_SAMPLES / rate_hz
    # A model that holds nothing is told apart: its pads leave as soon as the pull starts.
    lit = metrics["models"]["literature"]["channels"]
    assert lit["ammeter_current"]["rmse"] > 100 * cur["rmse"]


def test_report_overlays_current_and_force_around_each_detachment(reference) -> None:
    out, metrics = reference
    assert sorted(p.name for p in out.iterdir()) == [
        "detachment_1.png", "detachment_2.png", "metrics.json", "overview.png", "report.md"]
    report = (out / "report.md").read_text()
    assert "**Synthetic recording**" in report
    assert "- drive: **sequence**" in report and "- time base: **header stamps**" in report
    assert "from sequence status topic" in report
    assert "![detachment_1.png](detachment_1.png)" in report
    for det in metrics["models"]["magnetic_circuit"]["detachments"]:
        assert det["force"]["simulated"]["value"] > 5000.0  # the model's own detachment force


def test_one_instrument_model_for_the_node_the_synthesiser_and_validation() -> None:
    import math

    import numpy as np

    from magbrake_sim.nodes.rig_sensors import PARAMS

    params_file = REFERENCE_BAG.parents[1] / "rig.params.yaml"
    declared = {spec.name: spec.default for spec in PARAMS}  # the node's parameter defaults
    for c in instruments.DEFAULT_CHANNELS:
        assert (declared[f"{c.name}.noise_std_{c.unit}"], declared[f"{c.name}.resolution_{c.unit}"],
                declared[f"{c.name}.bandwidth_hz"]) == (c.noise_std, c.resolution, c.bandwidth_hz)
    specs, rate_hz = instruments.load_channel_specs(params_file)
    assert specs == list(instruments.DEFAULT_CHANNELS)
    assert rate_hz == instruments.DEFAULT_SAMPLE_RATE_HZ
    # The node's per-tick filter and the whole-signal low-pass are the same recursion, exact
    # for a ramp: the output lags it by the time constant 1/(2 pi f), whatever the step.
    bandwidth_hz = 500.0
    tau_s = 1.0 / (2.0 * math.pi * bandwidth_hz)
    for step_s in (1e-3, 1e-4):
        t = np.arange(0.0, 0.02, step_s)
        ramp = 4.0e4 * t  # [N] the pull's force ramp
        exact = 4.0e4 * (t - tau_s * (1.0 - np.exp(-t / tau_s)))
        np.testing.assert_allclose(instruments.low_pass(t, ramp, bandwidth_hz), exact,
                                   rtol=0, atol=1e-9)
        channel = instruments.Channel("load_cell", 0.0, 0.0, bandwidth_hz)
        ticked = []
        for k, value in enumerate(ramp):
            channel.filter(np.array([value]), step_s if k else 0.0)
            ticked.append(float(channel.filtered[0]))
        np.testing.assert_allclose(ticked, exact, rtol=0, atol=1e-9)
