"""``test_sequence``: the rig's own controller running the detachment test (the core's
TestSequence) and the supply profile (the core's SupplyProfile).

Tick n: from the circuit and pad state of tick n it updates the sequence (as the in-process
fixed-step loop does after each step) and publishes the supply voltage and actuator force
commands stamped t_n, which the circuit and the pad dynamics apply during tick n+1. With
``enabled: false`` it publishes no commands (an external controller commands the rig) but still
acknowledges ticks if the clock lists it as a participant.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from magbrake_msgs.msg import ActuatorCommand, CircuitState, PadState, SequenceStatus, SupplyCommand

from ..circuit import SupplyProfile
from ..sequence import Observation, TestSequence
from .common import (
    DiagnosticsReporter,
    MessageRing,
    ParamSpec,
    Participant,
    declare,
    farray,
    load_rig_config,
    nparray,
    set_stamp,
    spin_node,
)
from .messages import sequence_status
from .qos import qos_of
from .topics import (
    ACTUATOR_COMMAND,
    CIRCUIT_STATE,
    PAD_STATE,
    RAIL_FRAME,
    SEQUENCE_STATUS,
    SUPPLY_COMMAND,
)

__all__ = ["TestSequenceNode", "main"]

PARAMS = [
    ParamSpec("config_file", "", "rig configuration YAML ('' = default)", read_only=True),
    ParamSpec("enabled", True, "drive the rig (false: an external controller commands it)",
              read_only=True),
]


class TestSequenceNode(Participant):
    """Adapter over magbrake_sim.sequence.TestSequence."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("test_sequence", **kwargs)
        self.p = declare(self, PARAMS)
        cfg = load_rig_config(self.p["config_file"])
        self.n = cfg.pads.count
        self.sequence = TestSequence(cfg, self.n)
        self.profile = SupplyProfile.from_config(cfg)
        self.enabled = bool(self.p["enabled"])
        self.previous_current_A = 0.0
        self._reported: tuple[str | None, int] = (None, -1)  # (phase, detachments) published
        self.add_input("circuit", CircuitState, CIRCUIT_STATE)
        self.add_input("pads", PadState, PAD_STATE)
        self.supply_pub = self.create_publisher(SupplyCommand, SUPPLY_COMMAND.name,
                                                qos_of(SUPPLY_COMMAND))
        self.actuator_pub = self.create_publisher(ActuatorCommand, ACTUATOR_COMMAND.name,
                                                  qos_of(ACTUATOR_COMMAND))
        self.status_pub = self.create_publisher(SequenceStatus, SEQUENCE_STATUS.name,
                                                qos_of(SEQUENCE_STATUS))
        self.supply_messages = MessageRing(SupplyCommand)
        self.actuator_messages = MessageRing(ActuatorCommand)
        self.diagnostics = DiagnosticsReporter(self, "magbrake test sequence", self._diagnostics)
        # Warm up (JIT compilation of the actuator law) before joining the exchange.
        self.sequence.actuator_force(0.0, np.zeros(self.n), np.zeros(self.n))
        self.join()

    def ready(self, tick: int) -> bool:
        return not self.enabled or (self.has("circuit", tick) and self.has("pads", tick))

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        if not self.enabled:
            if tick == 0:
                return [(self.status_pub, self._status(tick, "off"))]
            return []
        t_s = self.t_ns(tick) * 1e-9
        circuit, pads = self.get("circuit", tick), self.get("pads", tick)
        pose = nparray(pads.pose, (self.n, 6))
        rate = nparray(pads.twist, (self.n, 6))
        current = float(circuit.ammeter_current_a)
        if tick > 0:
            dt_s = self.dt_ns * 1e-9
            self.sequence.update(Observation(
                t_s, pose[:, 1], rate[:, 1], np.asarray(pads.in_contact, dtype=bool), current,
                (current - self.previous_current_A) / dt_s))
        self.previous_current_A = current
        force = self.sequence.actuator_force(t_s, pose[:, 1], rate[:, 1])
        t_ns = self.t_ns(tick)
        # The supply command first: the circuit's next tick waits for it (the pads' next tick
        # waits for the EM loads, which come after the circuit).
        supply = self.supply_messages.at(tick, supply_voltage_v=self.profile(t_s))
        set_stamp(supply.header, t_ns)
        actuator = self.actuator_messages.at(tick, force_n=farray(force))
        set_stamp(actuator.header, t_ns)
        actuator.header.frame_id = RAIL_FRAME
        self.finished = self.sequence.finished
        return [(self.supply_pub, supply), (self.actuator_pub, actuator)]

    def compute_after(self, tick: int) -> list[tuple[Any, Any]]:
        if not self.enabled:
            return []
        key = (self.sequence.phase, len(self.sequence.detachments))
        if key == self._reported:
            return []
        self._reported = key
        return [(self.status_pub, self._status(tick, self.sequence.phase))]

    def _status(self, tick: int, phase: str) -> SequenceStatus:
        return sequence_status(self.sequence, tick, self.t_ns(tick), phase)

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        values = {**self.runtime.report(), "phase": self.sequence.phase if self.enabled else "off",
                  "detachments": str(len(self.sequence.detachments))}
        return 0, values["phase"], values


def main(args: list[str] | None = None) -> None:
    spin_node(TestSequenceNode, args)


if __name__ == "__main__":
    main()
