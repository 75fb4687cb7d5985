"""``magbrake bag synth``: a synthetic recording of the detachment test, made by the simulator
(labelled ``synthetic=true`` in the bag's metadata), for demos and the validation tests while
no test-centre recording is public.

The model runs its own test sequence (the rig's force control, two detachments). Its output is
sampled at the acquisition rate and the instruments add seeded white noise
(:data:`NOISE`); the winding's thermal drift is the core's lumped thermal model (enabled in
the default configuration), so it is in the current as the physics gives it.
Topics: instrument readings, supply command (100 Hz) and the actuator command per pad.
"""
from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ValidationError
from .topics import ACTUATOR_COMMAND, INSTRUMENTS, SUPPLY_COMMAND, bag_qos
from .typestore import magbrake_typestore
from .writer import BagWriter

__all__ = ["NOISE", "synthesise"]

# Instrument noise, one standard deviation, in the units of the channel: a 0.1 %-class
# ammeter on 100 A, a 10 kN load cell at 0.05 %, an LVDT at 2 µm.
NOISE = {"ammeter_current_A": 0.05, "supply_voltage_V": 0.02, "load_cell_N": 5.0,
         "displacement_m": 2.0e-6}
SUPPLY_COMMAND_PERIOD_S = 0.01  # [s] the supply set-point is re-sent at 100 Hz


def synthesise(out: Path | str, *, model: str = "magnetic_circuit", rate_hz: float = 1000.0,
               seed: int = 1, start_ns: int = 1_767_225_600_000_000_000,
               config: Path | None = None, command: str | None = None) -> dict[str, Any]:
    """Write the synthetic bag; returns what went into its metadata. ``start_ns`` [ns] is the
    bag time of t = 0 (default 2026-01-01T00:00:00Z)."""
    from magbrake_sim.simulate import simulate

    out = Path(out)
    if out.exists():
        from .errors import BagExistsError

        raise BagExistsError(f"{out} exists already, not overwriting.")
    result = simulate(str(config) if config else None, model=model)
    ts = result.timeseries
    n = int(result.summary["pads"])
    t_sim = ts["t_s"]
    t = np.arange(0.0, t_sim[-1] + 1e-12, 1.0 / rate_hz)  # acquisition instants [s]
    if len(t) < 2:
        raise ValidationError(f"model {model}: simulation too short to sample ({t_sim[-1]} s).")

    def at(column: str) -> np.ndarray:
        return np.interp(t, t_sim, ts[column])

    rng = np.random.default_rng(seed)
    current = at("ammeter_current_A") + rng.normal(0, NOISE["ammeter_current_A"], len(t))
    voltage_true = at("supply_voltage_V")
    voltage = voltage_true + rng.normal(0, NOISE["supply_voltage_V"], len(t))
    pull = np.stack([at(f"pad{k}_load_cell_N") for k in range(1, n + 1)], axis=1)
    load = pull + rng.normal(0, NOISE["load_cell_N"], pull.shape)
    gap = np.stack([at(f"pad{k}_gap_m") for k in range(1, n + 1)], axis=1)
    gap_meas = gap + rng.normal(0, NOISE["displacement_m"], gap.shape)
    temps = [c for c in ts if c.endswith("_temperature_C")]
    drift_K = float(ts[temps[0]][-1] - ts[temps[0]][0]) if temps else 0.0
    stamps = start_ns + np.round(t * 1e9).astype(np.int64)
    meta = {
        "synthetic": "true",
        "generator": "rig_bridge.synth",
        "model": model,
        "seed": str(seed),
        "rate_hz": f"{rate_hz:g}",
        "noise_sigma": ", ".join(f"{k}={v:g}" for k, v in NOISE.items()),
        "winding_temperature_rise_K": f"{drift_K:.4g}",
        "command": command or "magbrake bag synth " + " ".join(map(shlex.quote, sys.argv[3:])),
    }
    store = magbrake_typestore()
    T = store.types
    every = max(1, int(round(SUPPLY_COMMAND_PERIOD_S * rate_hz)))
    with BagWriter(out, typestore=store, compress=True, custom_data=meta) as bag:
        for spec in (INSTRUMENTS, SUPPLY_COMMAND, ACTUATOR_COMMAND):
            bag.add_topic(spec.name, spec.type, qos=[bag_qos(spec.qos)])
        for k, t_ns in enumerate(stamps.tolist()):
            stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
            header = T["std_msgs/msg/Header"](stamp=stamp, frame_id="rail")
            if k % every == 0:
                bag.write_message(SUPPLY_COMMAND.name, t_ns, T[SUPPLY_COMMAND.type](
                    header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
                    supply_voltage_v=float(voltage_true[k])))
            bag.write_message(ACTUATOR_COMMAND.name, t_ns, T[ACTUATOR_COMMAND.type](
                header=header, force_n=pull[k].copy()))
            bag.write_message(INSTRUMENTS.name, t_ns, T[INSTRUMENTS.type](
                header=header, sequence=k, ammeter_current_a=float(current[k]),
                supply_voltage_v=float(voltage[k]), load_cell_force_n=load[k].copy(),
                displacement_m=gap_meas[k].copy()))
    meta["detachments_s"] = [d["t_s"] for d in result.summary["detachments"]]
    meta["peak_current_A"] = result.summary["peak_current_A"]
    return meta
