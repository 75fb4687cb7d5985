"""nodes/cdr.py's CdrWriter writes bytes that rclpy's deserialisation (what any subscriber of
the rig's topics runs) reads back as the message it was given (no graph)."""
from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from magbrake_msgs.msg import CircuitState, InstrumentReadings, PadState
from magbrake_sim.nodes.cdr import CdrReader, CdrWriter
from test_cdr import _messages


def _same(a: Any, b: Any) -> bool:
    """Field by field, NaN equal to NaN."""
    if hasattr(a, "get_fields_and_field_types"):
        return all(_same(getattr(a, f), getattr(b, f)) for f in a.get_fields_and_field_types())
    if isinstance(a, (str, bytes, bool, int)) or (isinstance(a, list) and a and
                                                   isinstance(a[0], str)):
        return a == b
    return bool(np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True))


@pytest.mark.parametrize("message", _messages(), ids=lambda m: type(m).__name__)
def test_written_bytes_deserialise_to_the_message(message):
    data = CdrWriter(type(message))(message)
    assert _same(message, deserialize_message(data, type(message)))


def test_any_object_with_the_fields_numpy_arrays_included():
    header = SimpleNamespace(stamp=SimpleNamespace(sec=3, nanosec=500), frame_id="rail")
    readings = SimpleNamespace(header=header, sequence=7, ammeter_current_a=41.5,
                               supply_voltage_v=23.9, load_cell_force_n=np.array([1.0, 2.5]),
                               displacement_m=np.arange(2.0) * 1e-4)
    back = deserialize_message(CdrWriter(InstrumentReadings)(readings), InstrumentReadings)
    assert (back.header.stamp.sec, back.header.stamp.nanosec, back.header.frame_id) == \
        (3, 500, "rail")
    assert back.sequence == 7 and back.ammeter_current_a == 41.5
    assert list(back.load_cell_force_n) == [1.0, 2.5]
    decoded = CdrReader(InstrumentReadings)(CdrWriter(InstrumentReadings)(readings))
    assert list(decoded.displacement_m) == [0.0, 1e-4]
    pads = PadState(tick=2, in_contact=[True, False, True])
    assert list(deserialize_message(CdrWriter(PadState)(pads), PadState).in_contact) == \
        [True, False, True]
    empty = deserialize_message(CdrWriter(CircuitState)(CircuitState()), CircuitState)
    assert len(empty.pad_current_a) == 0
