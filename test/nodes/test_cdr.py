"""nodes/cdr.py decodes every per-tick input exactly as rclpy's deserialisation does (no graph)."""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from magbrake_msgs.msg import (
    ActuatorCommand,
    CircuitState,
    MagneticState,
    PadState,
    SolverStats,
    SupplyCommand,
    Tick,
)
from magbrake_sim.nodes.cdr import CDR_LE, CdrReader
from magbrake_sim.nodes.common import farray

PADS = 3


def _values(rng: np.random.Generator, n: int) -> Any:
    return farray(rng.normal(size=n))


def _messages() -> list[Any]:
    rng = np.random.default_rng(7)
    magnetic = MagneticState(
        tick=2**40 + 3, model="flux_map", current_a=_values(rng, PADS),
        force_n=_values(rng, 3 * PADS), moment_nm=_values(rng, 3 * PADS),
        flux_linkage_wb=_values(rng, PADS), incremental_inductance_h=_values(rng, PADS),
        dflux_dpose=_values(rng, 6 * PADS), energy_j=_values(rng, PADS),
        coenergy_j=_values(rng, PADS),
        solver=SolverStats(iterations=4, residual=1e-11, converged=False, compute_time_s=2e-5,
                           keys=["newton", "ls"], values=_values(rng, 2)))
    magnetic.header.frame_id = "rail"
    pads = PadState(tick=9, pose=_values(rng, 6 * PADS), twist=_values(rng, 6 * PADS),
                    gap_m=_values(rng, PADS), contact_force_n=_values(rng, 3 * PADS),
                    actuator_force_n=_values(rng, PADS), in_contact=[True, False, True])
    circuit = CircuitState(tick=1, supply_voltage_v=24.5, ammeter_current_a=-0.25,
                           pad_current_a=_values(rng, PADS), winding_temperature_k=farray([]),
                           winding_resistance_ohm=farray([np.nan] * PADS))
    supply = SupplyCommand(supply_voltage_v=12.0)
    supply.header.stamp.sec, supply.header.stamp.nanosec = 5, 999_999_999
    return [magnetic, pads, circuit, supply, ActuatorCommand(force_n=_values(rng, PADS)),
            Tick(tick=17, dt_s=1e-3)]


def _assert_same(decoded: Any, reference: Any, path: str) -> None:
    for name in type(reference).get_fields_and_field_types():
        ours, theirs = getattr(decoded, name), getattr(reference, name)
        where = f"{path}.{name}"
        if hasattr(theirs, "get_fields_and_field_types"):
            _assert_same(ours, theirs, where)
        elif isinstance(ours, np.ndarray):
            np.testing.assert_array_equal(ours, np.asarray(theirs), err_msg=where)
        else:
            assert ours == theirs and type(ours) is type(theirs), where


@pytest.mark.parametrize("msg", _messages(), ids=lambda m: type(m).__name__)
def test_decoded_fields_equal_rclpys(msg):
    data = serialize_message(msg)
    assert data[:4] == CDR_LE
    decoded = CdrReader(type(msg))(data)
    _assert_same(decoded, deserialize_message(data, type(msg)), type(msg).__name__)


def test_arrays_are_read_only_views_and_other_types_fall_back_to_rclpy():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    decoded = CdrReader(PadState)(serialize_message(_messages()[1]))
    assert decoded.pose.dtype == np.float64 and not decoded.pose.flags.writeable
    # A sequence of messages is not decoded here: rclpy builds the message.
    msg = DiagnosticArray(status=[DiagnosticStatus(name="a", message="b")])
    back = CdrReader(DiagnosticArray)(serialize_message(msg))
    assert isinstance(back, DiagnosticArray) and back.status[0].name == "a"
