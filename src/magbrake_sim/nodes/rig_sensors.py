"""``rig_sensors``: the rig's instruments as its data acquisition publishes them: ammeter,
supply voltage, a load cell on each pad's piston and a displacement transducer per pad, with
noise, quantisation, bandwidth and sample rate from the parameters (config/rig.params.yaml).
"""
from __future__ import annotations

from typing import Any

from magbrake_msgs.msg import CircuitState, InstrumentReadings, PadState

from .common import (
    DiagnosticsReporter,
    MessageRing,
    ParamSpec,
    Participant,
    declare,
    farray,
    nparray,
    set_stamp,
    spin_node,
)
from .instruments import DEFAULT_CHANNELS, DEFAULT_SAMPLE_RATE_HZ, Acquisition, Channel
from .qos import qos_of
from .topics import CIRCUIT_STATE, INSTRUMENT_READINGS, PAD_STATE, RAIL_FRAME

__all__ = ["RigSensorsNode", "main", "PARAMS", "acquisition_of"]

PARAMS = [
    ParamSpec("sample_rate_hz", DEFAULT_SAMPLE_RATE_HZ, "acquisition sample rate in simulation "
              "time [Hz]", 1e-3, 1e6, read_only=True),
    ParamSpec("seed", 1, "seed of the instrument noise (lockstep runs repeat exactly)", 0,
              2**31 - 1, read_only=True),
]
for _name, _unit, _noise, _lsb, _bw in DEFAULT_CHANNELS:
    PARAMS += [
        ParamSpec(f"{_name}.noise_std_{_unit}", _noise, f"{_name}: standard deviation of the "
                  f"additive noise [{_unit.upper()}]", 0.0, 1e6, read_only=True),
        ParamSpec(f"{_name}.resolution_{_unit}", _lsb, f"{_name}: quantisation step, 0 = none "
                  f"[{_unit.upper()}]", 0.0, 1e6, read_only=True),
        ParamSpec(f"{_name}.bandwidth_hz", _bw, f"{_name}: -3 dB bandwidth of the first-order "
                  "low-pass, 0 = none [Hz]", 0.0, 1e7, read_only=True),
    ]


def acquisition_of(p: dict[str, Any]) -> Acquisition:
    """The emulated acquisition from the values of :data:`PARAMS` (this node's, or the
    single-node real-time rig's, which declares the same ones)."""
    channels = [Channel(spec.name, p[f"{spec.name}.noise_std_{spec.unit}"],
                        p[f"{spec.name}.resolution_{spec.unit}"], p[f"{spec.name}.bandwidth_hz"])
                for spec in DEFAULT_CHANNELS]
    return Acquisition(channels, p["sample_rate_hz"], p["seed"])


class RigSensorsNode(Participant):
    """Emulated acquisition over the circuit and pad state of each tick."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("rig_sensors", **kwargs)
        self.p = declare(self, PARAMS)
        self.acquisition = acquisition_of(self.p)
        self.add_input("circuit", CircuitState, CIRCUIT_STATE)
        self.add_input("pads", PadState, PAD_STATE)
        self.pub = self.create_publisher(InstrumentReadings, INSTRUMENT_READINGS.name,
                                         qos_of(INSTRUMENT_READINGS))
        self.messages = MessageRing(InstrumentReadings)
        self.diagnostics = DiagnosticsReporter(self, "magbrake instruments",
                                               lambda: (0, "acquiring", self.runtime.report()))
        self.join()

    def ready(self, tick: int) -> bool:
        return self.has("circuit", tick) and self.has("pads", tick)

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        circuit, pads = self.get("circuit", tick), self.get("pads", tick)
        sample = self.acquisition.update(self.t_ns(tick), self.dt_ns * 1e-9, {
            "ammeter": nparray([circuit.ammeter_current_a]),
            "supply_voltage": nparray([circuit.supply_voltage_v]),
            "load_cell": nparray(pads.actuator_force_n),
            "displacement": nparray(pads.gap_m)})
        if sample is None:
            return []
        msg = self.messages.at(
            tick, sequence=self.acquisition.sequence - 1,
            ammeter_current_a=float(sample["ammeter"][0]),
            supply_voltage_v=float(sample["supply_voltage"][0]),
            load_cell_force_n=farray(sample["load_cell"]),
            displacement_m=farray(sample["displacement"]))
        set_stamp(msg.header, self.t_ns(tick))
        msg.header.frame_id = RAIL_FRAME
        return [(self.pub, msg)]


def main(args: list[str] | None = None) -> None:
    spin_node(RigSensorsNode, args)


if __name__ == "__main__":
    main()
