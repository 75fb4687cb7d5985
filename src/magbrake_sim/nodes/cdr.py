"""Reading the per-tick inputs of a participant straight from their serialised form.

rclpy turns every received message into a Python message object: about 10-20 µs per message
(the generated ``__init__`` builds a default for every field, nested headers included, then
each field is set), whatever its size, and a participant receives 2-4 such messages per tick.
A subscription with ``raw=True`` hands over the serialised bytes instead, and
:class:`CdrReader` decodes them with ``struct`` and ``numpy.frombuffer`` into a
:class:`types.SimpleNamespace` with the message's field names: numeric sequences become
read-only float64 / bool arrays (views on the bytes), nested messages namespaces, strings str.
Only plain little-endian CDR (XCDR1, encapsulation ``CDR_LE``, what rmw_fastrtps and
rmw_cyclonedds send for ROS 2 types) of the field types below is decoded; anything else is
handed to rclpy's own deserialisation, so the result is always right, at worst at rclpy's cost.
"""
from __future__ import annotations

import importlib
import struct
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np

__all__ = ["CdrReader", "CdrWriter", "CDR_LE", "blank"]

CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: plain CDR, little endian
_HEADER_BYTES = len(CDR_LE)
# Primitive field types: struct format (little endian) and size = alignment in XCDR1.
_PRIMITIVES = {
    "boolean": ("?", 1), "octet": ("B", 1), "uint8": ("B", 1), "int8": ("b", 1),
    "int16": ("h", 2), "uint16": ("H", 2), "int32": ("i", 4), "uint32": ("I", 4),
    "int64": ("q", 8), "uint64": ("Q", 8), "float": ("f", 4), "double": ("d", 8),
}
_NUMPY = {"boolean": np.bool_, "double": np.float64, "float": np.float32, "int32": np.int32,
          "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64, "uint8": np.uint8,
          "octet": np.uint8, "int8": np.int8, "int16": np.int16, "uint16": np.uint16}
_U32 = struct.Struct("<I")

# A decoding step: (bytes, offset) -> (value, next offset); offsets count from the payload start.
_Step = Callable[[bytes, int], tuple[Any, int]]


def _align(offset: int, size: int) -> int:
    return offset + (-offset % size)


def _primitive(fmt: str, size: int) -> _Step:
    unpack = struct.Struct("<" + fmt).unpack_from

    def step(data: bytes, at: int) -> tuple[Any, int]:
        at = _align(at, size)
        return unpack(data, _HEADER_BYTES + at)[0], at + size
    return step


def _string(data: bytes, at: int) -> tuple[str, int]:
    at = _align(at, 4)
    length = _U32.unpack_from(data, _HEADER_BYTES + at)[0]  # includes the terminating NUL
    start = _HEADER_BYTES + at + 4
    return data[start:start + max(length - 1, 0)].decode(), at + 4 + length


def _sequence(dtype: Any, size: int) -> _Step:
    def step(data: bytes, at: int) -> tuple[np.ndarray, int]:
        at = _align(at, 4)
        count = _U32.unpack_from(data, _HEADER_BYTES + at)[0]
        at = _align(at + 4, size) if count else at + 4
        values = np.frombuffer(data, dtype=dtype, count=count, offset=_HEADER_BYTES + at)
        return values, at + count * size
    return step


def _string_sequence(data: bytes, at: int) -> tuple[list[str], int]:
    at = _align(at, 4)
    count = _U32.unpack_from(data, _HEADER_BYTES + at)[0]
    at += 4
    out = []
    for _ in range(count):
        text, at = _string(data, at)
        out.append(text)
    return out, at


def _message_type(name: str) -> type:
    package, _, cls = name.partition("/")
    return getattr(importlib.import_module(f"{package}.msg"), cls)


def _plan(msg_type: type[Any]) -> _Step | None:
    """The decoding step of a message type, or None if a field type is not supported."""
    steps: list[tuple[str, _Step]] = []
    for name, kind in msg_type.get_fields_and_field_types().items():
        step: _Step | None
        if kind in _PRIMITIVES:
            step = _primitive(*_PRIMITIVES[kind])
        elif kind == "string":
            step = _string
        elif kind.startswith("sequence<") and kind.endswith(">"):
            inner = kind[len("sequence<"):-1]
            if inner in _NUMPY:
                step = _sequence(_NUMPY[inner], _PRIMITIVES[inner][1])
            elif inner == "string":
                step = _string_sequence
            else:
                return None  # sequences of messages, bounded sequences: rclpy decodes them
        elif "/" in kind and "<" not in kind and "[" not in kind:
            step = _plan(_message_type(kind))
            if step is None:
                return None
        else:
            return None  # arrays, bounded strings, wide strings
        steps.append((name, step))

    def decode(data: bytes, at: int) -> tuple[SimpleNamespace, int]:
        fields = {}
        for name, step in steps:
            fields[name], at = step(data, at)
        return SimpleNamespace(**fields), at
    return decode


class CdrReader:
    """Decodes serialised messages of one type into namespaces (see the module docstring)."""

    def __init__(self, msg_type: type[Any]) -> None:
        self.msg_type = msg_type
        self._decode = _plan(msg_type)

    def __call__(self, data: bytes) -> Any:
        """The message in ``data`` (a raw subscription's bytes): a namespace with the message's
        fields, or the message rclpy deserialises when the encoding or a field type is not
        one this reader decodes."""
        if self._decode is not None and data[:_HEADER_BYTES] == CDR_LE:
            return self._decode(data, 0)[0]
        from rclpy.serialization import deserialize_message

        return deserialize_message(data, self.msg_type)


# -- writing ------------------------------------------------------------------------------
# A writing step appends one field of ``value`` to the buffer; offsets count from the payload.
_WriteStep = Callable[[bytearray, Any], None]
_PAD = bytes(8)


def _pad(buf: bytearray, size: int) -> None:
    missing = -(len(buf) - _HEADER_BYTES) % size
    if missing:
        buf += _PAD[:missing]


def _write_primitive(fmt: str, size: int) -> _WriteStep:
    pack = struct.Struct("<" + fmt).pack

    def step(buf: bytearray, value: Any) -> None:
        _pad(buf, size)
        buf += pack(value)
    return step


def _write_string(buf: bytearray, value: str) -> None:
    data = value.encode()
    _pad(buf, 4)
    buf += _U32.pack(len(data) + 1)
    buf += data
    buf += b"\x00"


def _write_sequence(dtype: Any, size: int) -> _WriteStep:
    def step(buf: bytearray, value: Any) -> None:
        values = np.ascontiguousarray(value, dtype=dtype)
        _pad(buf, 4)
        buf += _U32.pack(values.size)
        if values.size:
            _pad(buf, size)
            buf += values.tobytes()
    return step


def _write_string_sequence(buf: bytearray, value: Any) -> None:
    _pad(buf, 4)
    buf += _U32.pack(len(value))
    for text in value:
        _write_string(buf, text)


def _write_plan(msg_type: type[Any]) -> _WriteStep | None:
    """The writing step of a message type, or None if a field type is not supported."""
    steps: list[tuple[str, _WriteStep]] = []
    for name, kind in msg_type.get_fields_and_field_types().items():
        step: _WriteStep | None
        if kind in _PRIMITIVES:
            step = _write_primitive(*_PRIMITIVES[kind])
        elif kind == "string":
            step = _write_string
        elif kind.startswith("sequence<") and kind.endswith(">"):
            inner = kind[len("sequence<"):-1]
            if inner in _NUMPY:
                step = _write_sequence(_NUMPY[inner], _PRIMITIVES[inner][1])
            elif inner == "string":
                step = _write_string_sequence
            else:
                return None
        elif "/" in kind and "<" not in kind and "[" not in kind:
            step = _write_plan(_message_type(kind))
            if step is None:
                return None
        else:
            return None
        steps.append((name, step))

    def write(buf: bytearray, value: Any) -> None:
        for name, step in steps:
            step(buf, getattr(value, name))
    return write


class CdrWriter:
    """Serialises objects that carry a message type's fields (the message itself, or any object
    with those attributes, numpy arrays for sequences) into plain little-endian CDR, the bytes
    that ``Publisher.publish`` accepts in place of a message: no message object to fill, no
    conversion of the arrays."""

    def __init__(self, msg_type: type[Any]) -> None:
        self.msg_type = msg_type
        plan = _write_plan(msg_type)
        if plan is None:
            raise TypeError(f"{msg_type.__name__}: a field type CdrWriter does not write")
        self._write = plan

    def __call__(self, value: Any) -> bytes:
        buf = bytearray(CDR_LE)
        self._write(buf, value)
        return bytes(buf)


def blank(msg_type: type[Any]) -> SimpleNamespace:
    """A namespace with the fields of a default ``msg_type`` message (nested messages as
    namespaces too): what :class:`CdrWriter` takes, refilled without rclpy's setters."""
    default = msg_type()
    fields = {}
    for name in msg_type.get_fields_and_field_types():
        value = getattr(default, name)
        fields[name] = blank(type(value)) if hasattr(value, "get_fields_and_field_types") \
            else value
    return SimpleNamespace(**fields)
