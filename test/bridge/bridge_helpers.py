"""Helpers of the bridge tests: small bags written by the bridge and by "other tools"
(rosbags' own writer, sqlite3 storage). A module of a unique name (not conftest), so that
importing it never picks another test folder's conftest."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from rig_bridge.writer import BagWriter

READINGS = "/magbrake/instruments/readings"
READINGS_TYPE = "magbrake_msgs/msg/InstrumentReadings"


def readings(store, k: int, t_ns: int, pads: int = 10):
    T = store.types
    return T[READINGS_TYPE](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id="rail"),
        sequence=k, ammeter_current_a=50.0 + k * 1e-3, supply_voltage_v=24.0,
        load_cell_force_n=np.full(pads, float(k)), displacement_m=np.zeros(pads))


def write_readings_bag(path: Path, store, count: int, *, period_ns: int = 1_000_000, **kw) -> Path:
    """A bridge-written bag with ``count`` readings at 1/period."""
    with BagWriter(path, typestore=store, **kw) as bag:
        bag.add_topic(READINGS, READINGS_TYPE)
        for k in range(count):
            bag.write_message(READINGS, k * period_ns, readings(store, k, k * period_ns))
    return path


def write_other_tool_bag(path: Path, store, *, storage: StoragePlugin, version: int = 9,
                         topic: str = "/chatter", msgtype: str = "std_msgs/msg/String",
                         count: int = 5) -> Path:
    """A bag written by rosbags' plain Writer, as another ROS 2 tool would."""
    with Writer(path, version=version, storage_plugin=storage) as w:
        conn = w.add_connection(topic, msgtype, typestore=store)
        for k in range(count):
            msg = store.types[msgtype](data=f"hello {k}") if msgtype.endswith("String") else None
            w.write(conn, 1_000 + k * 100_000_000, store.serialize_cdr(msg, msgtype))
    return path


def slice_bag(src: Path, dst: Path, start_ns: int) -> Path:
    """Copy the messages of ``src`` received at or after ``start_ns`` [ns] into ``dst``."""
    from rig_bridge.reader import open_bag

    with open_bag(src) as bag, BagWriter(dst, typestore=bag.typestore,
                                         custom_data=bag.custom_data) as out:
        for conn in bag.connections:
            out.add_topic(conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=conn.digest)
        for conn, t_ns, raw in bag.messages(start_ns=start_ns):
            out.write(conn.topic, t_ns, raw)
    return dst
