"""config/rig.params.yaml: every key is a parameter its node declares (with a description, and
a range for numbers), and the values agree with the rig configuration (config/default.yaml)."""
from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import yaml

from magbrake_sim.config import load_config
from magbrake_sim.em import MODEL_NAMES
from magbrake_sim.nodes.rig import NODES

PARAMS_FILE = Path(__file__).resolve().parents[2] / "config" / "rig.params.yaml"

MODULES = {**{name: module for name, (module, _) in NODES.items()},
           "current_controller": "magbrake_sim.nodes.controller"}


def _flatten(values: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in values.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


PARAMS = yaml.safe_load(PARAMS_FILE.read_text())


@pytest.mark.parametrize("node", sorted(MODULES))
def test_every_parameter_in_the_file_is_declared_with_a_description(node):
    specs = {s.name: s for s in importlib.import_module(MODULES[node]).PARAMS}
    given = _flatten(PARAMS[node]["ros__parameters"])
    # The wildcard section ("/**": config_file, use_sim_time) applies to nodes that declare it.
    for key, value in given.items():
        if key == "use_sim_time":
            continue
        assert key in specs, f"{node}: {key} is not a declared parameter"
        spec = specs[key]
        assert spec.description
        assert type(value) is type(spec.default), f"{node}.{key}: {value!r} vs {spec.default!r}"
        if isinstance(value, float) and not isinstance(value, bool):
            assert spec.min_value is not None and spec.min_value <= value <= spec.max_value


def test_values_agree_with_the_rig_configuration():
    cfg = load_config()
    p = {name: section["ros__parameters"] for name, section in PARAMS.items()}
    model = p["em_solver"]["model"] or cfg.electromagnetic.model
    assert model in MODEL_NAMES
    supply = p["supply_circuit"]
    assert supply["min_supply_voltage_v"] <= cfg.supply.voltage_V <= supply["max_supply_voltage_v"]
    assert supply["min_supply_voltage_v"] <= supply["safe_supply_voltage_v"] <= \
        supply["max_supply_voltage_v"]
    # The controller's feed-forward is the resistance the supply sees at 20 °C.
    pads = cfg.pad_parameters()
    parallel = 1.0 / sum(1.0 / q.resistance_ohm for q in pads)
    expected = parallel + cfg.circuit.ammeter_resistance_ohm + cfg.circuit.supply_resistance_ohm
    assert p["current_controller"]["feedforward_resistance_ohm"] == pytest.approx(expected,
                                                                                    rel=1e-3)
    assert p["clock"]["participants"] == list(__import__(
        "magbrake_sim.nodes.clock", fromlist=["x"]).DEFAULT_PARTICIPANTS)


def test_topics_module_imports_without_rclpy():
    import subprocess
    import sys

    code = ("import sys, magbrake_sim.nodes.topics as t; assert 'rclpy' not in sys.modules; "
            "print(len(t.TOPICS))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert int(out.stdout.strip()) >= 10


def test_the_test_sequence_commands_stay_within_the_actuator_limit():
    """Every actuator force the test sequence commands in the default run, on the graph's
    tick (the in-process fixed-step scheme the graph reproduces), is within pad_dynamics'
    max_actuator_force_n, which would otherwise reject it and hold the previous command."""
    import numpy as np

    from magbrake_sim.simulate import simulate

    params = PARAMS["pad_dynamics"]["ros__parameters"]
    tick_s = PARAMS["clock"]["ros__parameters"]["dt_s"]
    cfg = load_config().with_changes(**{"simulation.fixed_step_s": tick_s})
    ts = simulate(cfg, method="fixed").timeseries
    forces = np.stack([ts[f"pad{k}_load_cell_N"] for k in range(1, cfg.pads.count + 1)])
    assert forces.max() > 0.0, "no pull in the default run"
    assert np.abs(forces).max() <= params["max_actuator_force_n"]
