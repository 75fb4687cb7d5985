"""``magbrake bag synth``: a synthetic recording of the detachment test, made by the simulator
(labelled ``synthetic=true`` in the bag's metadata), for demos and the validation tests while
no test-centre recording is public.

The model runs the rig's own test sequence (force control pulling until detachment, position
control lifting and lowering the pad, twice by default). The recording holds what the rig
graph publishes, made the same way:

- instrument readings: the simulated signals, updated every ``input_step_s`` (the emulated
  tick), through the rig_sensors node's instrument model (``magbrake_sim.nodes.instruments``:
  low-pass, sampling at the acquisition rate, seeded noise, quantisation) with its parameters
  (the node's defaults, or a ROS parameter file's ``rig_sensors`` section);
- the actuator force each pad's actuator applied (``/magbrake/command/actuator_force``) and
  the supply set-point (``/magbrake/command/supply_voltage``, 100 Hz), free of noise;
- the test sequence's status (``/magbrake/sequence/status``): its phases and detachments,
  published at each change, as the test_sequence node does.

Log times and header stamps are the simulation's time (``start_ns`` + t). The winding's
thermal drift is the core's lumped thermal model (enabled in the default configuration).
"""
from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from magbrake_sim.nodes import instruments
from magbrake_sim.nodes.topics import SEQUENCE_STATUS

from .errors import BagExistsError, ValidationError
from .record_cli import TIME_BASE_SIM
from .topics import ACTUATOR_COMMAND, INSTRUMENTS, SUPPLY_COMMAND, bag_qos
from .typestore import magbrake_typestore
from .writer import BagWriter

__all__ = ["synthesise", "noise_sigma", "INPUT_STEP_S"]

SUPPLY_COMMAND_PERIOD_S = 0.01  # [s] the supply set-point is re-sent at 100 Hz
INPUT_STEP_S = 1.0e-4  # [s] instruments' input update (the simulation's output interval)


def noise_sigma(specs: list[instruments.ChannelSpec]) -> dict[str, float]:
    """Noise standard deviation per channel, by the validation's channel names."""
    names = {"ammeter": "ammeter_current_A", "supply_voltage": "supply_voltage_V",
             "load_cell": "load_cell_N", "displacement": "displacement_m"}
    return {names[s.name]: s.noise_std for s in specs}


def synthesise(out: Path | str, *, model: str = "magnetic_circuit",
               rate_hz: float = instruments.DEFAULT_SAMPLE_RATE_HZ, seed: int = 1,
               start_ns: int = 1_767_225_600_000_000_000, config: Path | None = None,
               command: str | None = None, instrument_params: Path | None = None,
               input_step_s: float = INPUT_STEP_S) -> dict[str, Any]:
    """Write the synthetic bag; returns what went into its metadata. ``start_ns`` [ns] is the
    bag time of t = 0 (default 2026-01-01T00:00:00Z). ``instrument_params``: a ROS parameter
    file whose ``rig_sensors`` section sets the instruments (default: the node's defaults)."""
    from magbrake_sim.circuit import SupplyProfile
    from magbrake_sim.config import load_config
    from magbrake_sim.simulate import simulate

    from .validation.run import command_signal, run_config

    out = Path(out)
    if out.exists():
        raise BagExistsError(f"{out} exists already, not overwriting.")
    if instrument_params is not None:
        specs = instruments.load_channel_specs(instrument_params)[0]
    else:
        specs = list(instruments.DEFAULT_CHANNELS)
    # The tolerance and output rows validation runs with; the instruments' input every row.
    cfg = run_config(load_config(str(config) if config else None),
                     output_interval_s=input_step_s)
    # The supply set-point as the recorded command stream, which is what drives the run (and
    # what validation replays): the profile sampled every SUPPLY_COMMAND_PERIOD_S.
    profile = SupplyProfile.from_config(cfg)
    horizon_s = cfg.simulation.duration_s or cfg.simulation.max_duration_s
    t_cmd = np.arange(0.0, horizon_s + SUPPLY_COMMAND_PERIOD_S, SUPPLY_COMMAND_PERIOD_S)
    v_cmd = np.array([profile(t) for t in t_cmd])
    result = simulate(cfg, model=model, supply_voltage_V=command_signal(t_cmd, v_cmd))
    ts = result.timeseries
    n = int(result.summary["pads"])
    t_sim = ts["t_s"]
    if len(t_sim) < 2 or t_sim[-1] * rate_hz < 1:
        raise ValidationError(f"model {model}: simulation too short to sample ({t_sim[-1]} s).")

    # The instruments, updated at every output row as the node is at every tick.
    acquisition = instruments.Acquisition([instruments.Channel.of(s) for s in specs], rate_hz,
                                          seed)
    pads = range(1, n + 1)
    inputs = {"ammeter": ts["ammeter_current_A"][:, None],
              "supply_voltage": ts["supply_voltage_V"][:, None],
              "load_cell": np.stack([ts[f"pad{k}_load_cell_N"] for k in pads], axis=1),
              "displacement": np.stack([ts[f"pad{k}_gap_m"] for k in pads], axis=1)}
    t_ns_rel = np.round(t_sim * 1e9).astype(np.int64)
    samples: list[tuple[int, int, dict[str, np.ndarray]]] = []  # (t [ns], row, sample)
    previous = t_sim[0]
    for row, t in enumerate(t_sim):
        sample = acquisition.update(int(t_ns_rel[row]), float(t - previous),
                                    {name: v[row] for name, v in inputs.items()})
        previous = t
        if sample is not None:
            samples.append((int(t_ns_rel[row]), row, sample))

    temps = [c for c in ts if c.endswith("_temperature_C")]
    drift_K = float(ts[temps[0]][-1] - ts[temps[0]][0]) if temps else 0.0
    meta: dict[str, Any] = {  # custom_data (strings), then the run's figures
        "synthetic": "true",
        "generator": "rig_bridge.synth",
        "model": model,
        "seed": str(seed),
        "rate_hz": f"{rate_hz:g}",
        "instruments": instruments.specs_to_json(specs, rate_hz),
        "time_base": TIME_BASE_SIM,
        "winding_temperature_rise_K": f"{drift_K:.4g}",
        "command": command or "magbrake bag synth " + " ".join(map(shlex.quote, sys.argv[3:])),
    }
    store = magbrake_typestore()
    T = store.types

    def header(t_ns: int, frame: str):
        stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    status_at = _status_messages(result.summary, T, header, start_ns)
    supply_at = [(start_ns + int(round(t * 1e9)), float(v))
                 for t, v in zip(t_cmd, v_cmd, strict=True) if t <= t_sim[-1] + 1e-12]
    with BagWriter(out, typestore=store, compress=True, custom_data=meta,
                   regenerable=True) as bag:
        for spec in (INSTRUMENTS, SUPPLY_COMMAND, ACTUATOR_COMMAND, SEQUENCE_STATUS):
            bag.add_topic(spec.name, spec.type, qos=[bag_qos(spec.qos)])
        for k, (t_rel, row, sample) in enumerate(samples):
            t_ns = start_ns + t_rel
            while status_at and status_at[0][0] <= t_ns:
                bag.write_message(SEQUENCE_STATUS.name, *status_at.pop(0))
            while supply_at and supply_at[0][0] <= t_ns:
                t_cmd_ns, volts = supply_at.pop(0)
                bag.write_message(SUPPLY_COMMAND.name, t_cmd_ns, T[SUPPLY_COMMAND.type](
                    header=header(t_cmd_ns, ""), supply_voltage_v=volts))
            bag.write_message(ACTUATOR_COMMAND.name, t_ns, T[ACTUATOR_COMMAND.type](
                header=header(t_ns, "rail"), force_n=inputs["load_cell"][row].copy()))
            bag.write_message(INSTRUMENTS.name, t_ns, T[INSTRUMENTS.type](
                header=header(t_ns, "rail"), sequence=k,
                ammeter_current_a=float(sample["ammeter"][0]),
                supply_voltage_v=float(sample["supply_voltage"][0]),
                load_cell_force_n=sample["load_cell"].copy(),
                displacement_m=sample["displacement"].copy()))
        for t_ns, message in status_at:
            bag.write_message(SEQUENCE_STATUS.name, t_ns, message)
    meta["detachments_s"] = [d["t_s"] for d in result.summary["detachments"]]
    meta["peak_current_A"] = result.summary["peak_current_A"]
    meta["phases"] = result.summary["phases"]
    meta["noise_sigma"] = noise_sigma(specs)
    return meta


def _status_messages(summary: dict[str, Any], T, header, start_ns: int) -> list[tuple[int, Any]]:
    """(log time [ns], SequenceStatus) at every phase change and detachment, each holding the
    log so far, as the test_sequence node publishes it (latched)."""
    phases = [(float(p["t_s"]), str(p["phase"])) for p in summary["phases"]]
    detachments = sorted(summary["pad_detachments"], key=lambda d: d["t_detected_s"])
    events = sorted({t for t, _ in phases} | {float(d["t_detected_s"]) for d in detachments})
    out = []
    for t in events:
        log = [p for p in phases if p[0] <= t]
        done = [d for d in detachments if d["t_detected_s"] <= t]
        t_ns = start_ns + int(round(t * 1e9))
        cycles = sum(1 for _, name in log if name == "hold")
        out.append((t_ns, T[SEQUENCE_STATUS.type](
            header=header(t_ns, ""), tick=0, phase=log[-1][1], cycles_completed=cycles,
            finished=log[-1][1] == "done",
            detachment_pad=np.array([d["pad"] for d in done], dtype=np.uint32),
            detachment_cycle=np.array([d["cycle"] for d in done], dtype=np.uint32),
            detachment_time_s=np.array([d["t_s"] for d in done], dtype=float),
            detachment_force_n=np.array([d["load_cell_N"] for d in done], dtype=float),
            phase_time_s=np.array([p[0] for p in log], dtype=float),
            phase_name=[p[1] for p in log])))
    return out
