"""``recorder`` (run by ``rig --out``): keeps the rig's per-tick results and writes the same
timeseries.csv, summary.json and plot.png as the in-process simulator (magbrake_sim.outputs),
so the two can be compared directly.

It is a passive subscriber: the clock does not wait for it, so recording costs the graph no
tick rate. Its subscriptions are reliable with queues deep enough to hold every tick of
``PASSIVE_QUEUE_S`` of lag, and the launcher waits at the end until it has every tick up to the
clock's final one (:meth:`RecorderNode.missing`, nothing silently lost). Without a clock (the
single-node real-time rig) the inputs themselves open their ticks. In lockstep the clock keeps
several ticks open, so the rig may compute a few ticks beyond the one at which the clock
finished (the test sequence's end); the results are cut at the clock's final tick
(``final_tick``).
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from rclpy.clock import Clock

from magbrake_msgs.msg import (
    ActuatorCommand,
    CircuitState,
    MagneticState,
    PadState,
    SequenceStatus,
    SupplyCommand,
)

from ..circuit import SupplyCircuit
from ..config import RigConfig
from ..em import create_model
from ..rig import field_work_J, supply_power_and_loss_W
from ..simulate import run_parameters, run_summary, timeseries_columns
from .common import STEADY, Participant, nparray, time_ns_of
from .messages import KELVIN_OFFSET
from .qos import profile, qos_of
from .topics import (
    ACTUATOR_COMMAND,
    CIRCUIT_STATE,
    MAGNETIC_STATE,
    PAD_STATE,
    SEQUENCE_STATUS,
    SUPPLY_COMMAND,
)

__all__ = ["RecorderNode", "PASSIVE_QUEUE_S"]

PASSIVE_QUEUE_S = 10.0  # [s] of wall-clock lag at 1 kHz that the input queues hold
JOIN_CHECK_S = 0.05  # [s] period of the check for the inputs' publishers before joining


class RecorderNode(Participant):
    """Collects rows on the output grid of the rig configuration and the summary figures."""

    def __init__(self, cfg: RigConfig, *, commands_from_sequence: bool, method: str,
                 **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.cfg = cfg
        self.n = cfg.pads.count
        self.circuit = SupplyCircuit(cfg)  # for the fold-back voltage shown in the CSV
        # Its compiled kernel loaded now, not in the first tick's callback.
        self.circuit.effective_supply_voltage(0.0, 0.0)
        self.thermal = bool(np.any(self.circuit.params.thermal_enabled))
        self.commands_from_sequence = commands_from_sequence
        self.method = method
        self.interval_ns = int(round(cfg.simulation.output_interval_s * 1e9))
        self.next_ns = 0
        self.rows: list[tuple[int, np.ndarray]] = []  # (tick, row) on the output grid
        # tick -> (row, wall time [s], energy terms [J], magnetic energy [J])
        self.recent: dict[int, tuple[np.ndarray, float, np.ndarray, float]] = {}
        self.model = ""
        self.peaks: list[tuple[int, float, float, float]] = []  # tick, t, ammeter, load cell 1
        self.sequence_status: SequenceStatus | None = None
        self.wall_start = time.perf_counter()
        self.wall_s = 0.0
        self.last_tick = -1
        # Energy integrals as Rig.step accumulates them (supply, resistive loss, field work), the
        # magnetic energy of tick 0, and what a tick needs of the one before it.
        self.energy = np.zeros(3)
        self.magnetic_energy_start_J: float | None = None
        self._previous: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._early_commands: list[tuple[str, Any]] = []
        self.acknowledges = False  # passive: the clock never waits for the recorder
        deep = profile(CIRCUIT_STATE.qos._replace(depth=int(PASSIVE_QUEUE_S * 1000)))
        self.add_input("circuit", CircuitState, CIRCUIT_STATE, deep)
        self.add_input("pads", PadState, PAD_STATE, deep)
        self.add_input("magnetic", MagneticState, MAGNETIC_STATE, deep)
        if commands_from_sequence:
            # As deep as the states: a lagging recorder must not lose a command of the queue.
            self.inbox["supply"], self.inbox["actuator"] = {}, {}
            self.subscribe_decoded(SupplyCommand, SUPPLY_COMMAND,
                                   lambda m: self._command("supply", m), qos=profile(
                                       SUPPLY_COMMAND.qos._replace(depth=deep.depth)))
            self.subscribe_decoded(ActuatorCommand, ACTUATOR_COMMAND,
                                   lambda m: self._command("actuator", m), qos=profile(
                                       ACTUATOR_COMMAND.qos._replace(depth=deep.depth)))
        self.create_subscription(SequenceStatus, SEQUENCE_STATUS.name, self._on_status,
                                 qos_of(SEQUENCE_STATUS))
        # The clock starts once the recorder subscribed to the ticks: subscribe to them only
        # when every input topic has a publisher, so that tick 0 is not published before the
        # recorder's inputs are matched.
        # (a steady-clock timer: this node runs on /clock, which starts only after the join)
        self._join_timer = self.create_timer(JOIN_CHECK_S, self._join_when_discovered,
                                             clock=Clock(clock_type=STEADY))

    def _join_when_discovered(self) -> None:
        if self._join_timer.is_canceled():
            return
        inputs = (CIRCUIT_STATE, PAD_STATE, MAGNETIC_STATE)
        if all(self.count_publishers(topic.name) > 0 for topic in inputs):
            self._join_timer.cancel()
            self.join()

    def on_input(self, key: str, msg: Any) -> None:
        tick = int(msg.tick)
        if self.dt_ns == 0 and tick > 0:  # no clock's Tick (the single layout): from stamps
            self.dt_ns = time_ns_of(msg.header.stamp) // tick
        if self.dt_ns:
            self.opened_tick = max(self.opened_tick, tick)
        super().on_input(key, msg)
        self._file_early_commands()

    def _on_tick(self, msg: Any) -> None:
        super()._on_tick(msg)
        self._file_early_commands()

    def _file_early_commands(self) -> None:
        """Commands that came before the tick length was known, filed by their stamps."""
        if self.dt_ns and self._early_commands:
            early, self._early_commands = self._early_commands, []
            for key, msg in early:
                self._command(key, msg)

    def missing(self, final_tick: int) -> int:
        """Ticks up to ``final_tick`` not recorded yet (0: complete)."""
        return max(final_tick - self.last_tick, 0)

    def _command(self, key: str, msg: Any) -> None:
        if not self.dt_ns:  # before the first Tick (delivery order between topics is free)
            self._early_commands.append((key, msg))
            return
        stamp = time_ns_of(msg.header.stamp)
        if stamp % self.dt_ns == 0:
            self.keep(key, stamp // self.dt_ns, msg)
            self.try_advance()

    def _on_status(self, msg: SequenceStatus) -> None:
        if self.sequence_status is None or msg.tick >= self.sequence_status.tick:
            self.sequence_status = msg

    def ready(self, tick: int) -> bool:
        keys = ["circuit", "pads", "magnetic"]
        if self.commands_from_sequence:
            keys += ["supply", "actuator"]
        return all(self.has(k, tick) for k in keys)

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        t_ns = self.t_ns(tick)
        circuit, pads, mag = (self.get(k, tick) for k in ("circuit", "pads", "magnetic"))
        self.model = mag.model
        supply = float(circuit.ammeter_current_a)
        if self.commands_from_sequence:
            voltage = self.circuit.effective_supply_voltage(
                self.get("supply", tick).supply_voltage_v, supply)
            load = nparray(self.get("actuator", tick).force_n)
        else:
            voltage, load = float(circuit.supply_voltage_v), nparray(pads.actuator_force_n)
        t_s = t_ns * 1e-9
        if tick > 0:  # as the in-process tracker: the state after each step
            self.peaks.append((tick, t_s, supply, float(load[0])))
        current = nparray(circuit.pad_current_a)
        gap = nparray(pads.gap_m)
        per_pad = np.stack([current, gap, nparray(mag.force_n, (self.n, 3))[:, 1],
                            nparray(pads.contact_force_n, (self.n, 3))[:, 1], load],
                           axis=1).ravel()
        parts = [np.array([t_s, voltage, supply, load[0], gap[0]]), per_pad]
        if self.thermal:
            parts.append(nparray(circuit.winding_temperature_k) - KELVIN_OFFSET)
        row = np.concatenate(parts)
        if t_ns >= self.next_ns - 1:
            self.rows.append((tick, row))
            self.next_ns += self.interval_ns
        magnetic_energy = self._energies(tick, circuit, pads, mag, current, supply)
        self.last_tick = tick
        self.wall_s = time.perf_counter() - self.wall_start
        self.recent[tick] = (row, self.wall_s, self.energy.copy(), magnetic_energy)
        for old in [k for k in self.recent if k <= tick - self.history_ticks]:
            del self.recent[old]
        return []

    def _energies(self, tick: int, circuit: Any, pads: Any, mag: Any, current: np.ndarray,
                  supply: float) -> float:
        """Add tick's step to the energy integrals (the formulas of Rig.step: the supply
        voltage set for the tick, the resistances at the start of the tick); returns the
        magnetic energy at the tick."""
        force = np.concatenate([nparray(mag.force_n, (self.n, 3)),
                                nparray(mag.moment_nm, (self.n, 3))], axis=1)
        pose = nparray(pads.pose, (self.n, 6))
        if self._previous is not None:
            resistance, force_before, pose_before = self._previous
            if self.commands_from_sequence and self.has("supply", tick - 1):
                set_voltage = float(self.get("supply", tick - 1).supply_voltage_v)
            else:  # an external controller: the terminal voltage (no fold-back droop)
                set_voltage = float(circuit.supply_voltage_v)
            power, loss = supply_power_and_loss_W(self.circuit, set_voltage, supply, resistance,
                                                  current)
            dt_s = self.dt_ns * 1e-9
            self.energy += (dt_s * power, dt_s * loss,
                            field_work_J(force_before, force, pose_before, pose))
        self._previous = (nparray(circuit.winding_resistance_ohm).copy(), force, pose.copy())
        magnetic_energy = float(np.sum(nparray(mag.energy_j))) + \
            self.circuit.mutual_energy_J(current)
        if self.magnetic_energy_start_J is None:
            self.magnetic_energy_start_J = magnetic_energy
        return magnetic_energy

    def _model_parameters(self) -> dict[str, Any]:
        """The in-process summary's ``model_parameters``: the model the EM solver ran
        (``describe()`` of the same model built from the same configuration)."""
        name = self.model or self.cfg.electromagnetic.model
        try:
            return create_model(name, self.cfg).describe()
        except Exception as exc:  # the summary must not be lost for a description
            return {"model": name, "error": str(exc)}

    def _final(self, final_tick: int | None) -> int:
        """The last tick of the results: the clock's final tick if given and recorded."""
        if final_tick is None or final_tick > self.last_tick:
            return self.last_tick
        return final_tick

    # -- results -------------------------------------------------------------------------
    def columns(self) -> list[str]:
        return list(timeseries_columns(self.n, self.thermal))

    def timeseries(self, final_tick: int | None = None) -> dict[str, np.ndarray]:
        final = self._final(final_tick)
        rows = [row for tick, row in self.rows if tick <= final]
        if final >= 0 and (not self.rows or self.rows[-1][0] < final) and final in self.recent:
            rows.append(self.recent[final][0])  # the end of the run, off the output grid
        data = np.array(rows) if rows else np.zeros((0, len(self.columns())))
        return {name: data[:, k] for k, name in enumerate(self.columns())}

    def summary(self, final_tick: int | None = None) -> dict[str, Any]:
        final = self._final(final_tick)
        ts = self.timeseries(final)
        peaks = [p for p in self.peaks if p[0] <= final]
        # max() keeps the first of equal values, as the in-process tracker's strict '>'.
        peak_current = max(peaks, key=lambda p: p[2], default=(0, 0.0, -math.inf, -math.inf))
        peak_load = max(peaks, key=lambda p: p[3], default=(0, 0.0, -math.inf, -math.inf))
        wall_s = self.recent[final][1] if final in self.recent else self.wall_s
        energy, magnetic_energy = (self.recent[final][2:] if final in self.recent else
                                   (self.energy, self.magnetic_energy_start_J or 0.0))
        status = self.sequence_status
        detachments, phases, steady = [], [], None
        if status is not None:
            rows = zip(status.detachment_pad, status.detachment_cycle, status.detachment_time_s,
                       status.detachment_force_n, strict=True)
            detachments = [{"pad": int(p), "cycle": int(c), "t_s": float(t),
                            "load_cell_N": float(f)} for p, c, t, f in rows]
            phases = [{"t_s": float(t), "phase": p}
                      for t, p in zip(status.phase_time_s, status.phase_name, strict=True)]
            pull = [p["t_s"] for p in phases if p["phase"] == "pull"]
            if pull and ts["t_s"].size:
                steady = float(np.interp(pull[0], ts["t_s"], ts["ammeter_current_A"]))
        sim_time = final * self.dt_ns * 1e-9 if final >= 0 else 0.0
        supply_voltage = float(ts["supply_voltage_V"][0]) if ts["t_s"].size else 0.0
        return run_summary(
            self.cfg, model=self.model, pads=self.n, topology=self.cfg.circuit.topology,
            method=self.method, parameters=run_parameters(
                self.cfg, float(self.circuit.profile(0.0)) if self.commands_from_sequence
                else supply_voltage),
            model_parameters=self._model_parameters(), sim_time_s=sim_time, wall_time_s=wall_s,
            steady_current_A=steady,
            steady_current_expected_A=float(self.circuit.steady_current_A(supply_voltage)),
            peak_current=(peak_current[2], peak_current[1]),
            peak_load=(peak_load[3], peak_load[1]), pad_detachments=detachments,
            phases=phases,
            energy=(float(energy[0]), float(energy[1]),
                    magnetic_energy - (self.magnetic_energy_start_J or 0.0), float(energy[2])),
            extra={"tick_s": self.dt_ns * 1e-9, "ticks": final + 1})

    def write(self, out_dir: str, *, plot: bool = True, final_tick: int | None = None,
              extra: dict[str, Any] | None = None) -> dict[str, str]:
        from ..outputs import RunData, write_outputs
        summary = {**self.summary(final_tick), **(extra or {})}
        return write_outputs(RunData(self.timeseries(final_tick), summary), out_dir, plot=plot)
