"""The bag writer: round trip, never overwrite, never leave a corrupt bag, bounded loss."""
from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import pytest

from bridge_helpers import READINGS, READINGS_TYPE, readings, write_readings_bag
from rig_bridge.errors import BagError, BagExistsError, BagTypeError
from rig_bridge.reader import open_bag
from rig_bridge.recover import recover
from rig_bridge.writer import WRITER_RECORD, BagWriter


def test_round_trip_keeps_every_message_and_custom_data(tmp_path, store) -> None:
    path = write_readings_bag(tmp_path / "bag", store, 500, custom_data={"synthetic": "true"})
    assert not (tmp_path / "bag.partial").exists()
    with open_bag(path) as bag:
        topics = [(t.name, t.msgtype, t.count) for t in bag.topics()]
        assert topics == [(READINGS, READINGS_TYPE, 500)]
        assert bag.custom_data == {"synthetic": "true"}
        seqs = [bag.deserialize(raw, c.msgtype).sequence for c, _, raw in bag.messages()]
    assert seqs == list(range(500))


def test_refuses_to_overwrite_a_bag(tmp_path, store) -> None:
    path = write_readings_bag(tmp_path / "bag", store, 3)
    before = sorted(p.stat().st_mtime_ns for p in path.iterdir())
    with pytest.raises(BagExistsError, match="bag exists already, not overwriting"):
        BagWriter(path, typestore=store)
    assert sorted(p.stat().st_mtime_ns for p in path.iterdir()) == before


def test_refuses_when_a_partial_recording_exists(tmp_path, store) -> None:
    (tmp_path / "bag.partial").mkdir()
    with pytest.raises(BagExistsError, match=r"bag\.partial exists already"):
        BagWriter(tmp_path / "bag", typestore=store)


def test_failure_while_writing_leaves_nothing(tmp_path, store) -> None:
    with pytest.raises(RuntimeError, match="boom"):
        with BagWriter(tmp_path / "bag", typestore=store) as bag:
            bag.add_topic(READINGS, READINGS_TYPE)
            bag.write_message(READINGS, 0, readings(store, 0, 0))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_unknown_type_is_refused(tmp_path, store) -> None:
    with BagWriter(tmp_path / "bag", typestore=store) as bag:
        with pytest.raises(BagTypeError, match="unknown message type 'foo_msgs/msg/Bar'"):
            bag.add_topic("/foo", "foo_msgs/msg/Bar")
        bag.add_topic(READINGS, READINGS_TYPE)
        bag.write_message(READINGS, 0, readings(store, 0, 0))


def test_abrupt_stop_loses_at_most_the_open_chunk(tmp_path, store) -> None:
    """The state a SIGKILL leaves: whatever reached the OS. Every message written before the
    last chunk close reads back; only the open chunk's messages are lost."""
    period_ns = 100_000_000
    bag = BagWriter(tmp_path / "bag", typestore=store, chunk_period_ns=period_ns).open()
    bag.add_topic(READINGS, READINGS_TYPE)
    for k in range(300):
        bag.write_message(READINGS, k * 1_000_000, readings(store, k, k * 1_000_000))
    assert bag.flush_due(time.monotonic_ns() + period_ns)  # the timer would close it now
    for k in range(300, 350):  # these sit in the open chunk at the "kill"
        bag.write_message(READINGS, k * 1_000_000, readings(store, k, k * 1_000_000))
    shutil.copytree(tmp_path / "bag.partial", tmp_path / "killed.partial")  # OS-level state
    bag.abort()
    report = recover(tmp_path / "killed.partial")
    assert report.destination == tmp_path / "killed"
    assert report.messages == 300 and not report.complete
    with open_bag(report.destination) as out:
        assert out.topics()[0].count == 300


def test_recover_command_line(tmp_path, store, capsys) -> None:
    from magbrake_sim.cli import main

    bag = BagWriter(tmp_path / "run", typestore=store, chunk_bytes=4096).open()
    bag.add_topic(READINGS, READINGS_TYPE)
    for k in range(100):
        bag.write_message(READINGS, k * 1_000_000, readings(store, k, k * 1_000_000))
    assert bag.flush_due(time.monotonic_ns() + 10**10)
    assert main(["bag", "recover", str(tmp_path / "run.partial")]) == 0
    assert "recovered 100 messages" in capsys.readouterr().out
    assert main(["bag", "recover", str(tmp_path / "run.partial")]) == 1  # "run" exists now
    assert "run exists already, not overwriting" in capsys.readouterr().err
    bag.abort()


def test_recover_with_nothing_complete(tmp_path) -> None:
    from rig_bridge.errors import BagError

    (tmp_path / "x.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x01\xff\xff")
    with pytest.raises(BagError, match=r"x\.mcap: no complete message found"):
        recover(tmp_path / "x.mcap")
    assert not (tmp_path / "x_recovered").exists()


# -- parent folders ---------------------------------------------------------------------------

def test_missing_parent_folders_are_created(tmp_path, store) -> None:
    path = write_readings_bag(tmp_path / "runs" / "day1" / "bag", store, 3)
    with open_bag(path) as bag:
        assert bag.topics()[0].count == 3
    assert sorted(p.name for p in (tmp_path / "runs" / "day1").iterdir()) == ["bag"]


def test_aborted_write_removes_only_the_parents_it_created(tmp_path, store) -> None:
    (tmp_path / "runs").mkdir()
    with pytest.raises(RuntimeError, match="boom"):
        with BagWriter(tmp_path / "runs" / "a" / "b" / "bag", typestore=store) as bag:
            bag.add_topic(READINGS, READINGS_TYPE)
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == [tmp_path / "runs"]
    assert list((tmp_path / "runs").iterdir()) == []


def test_a_file_in_the_parent_path_is_an_error(tmp_path, store) -> None:
    (tmp_path / "runs").write_text("not a folder")
    with pytest.raises(BagError, match=r"runs/acq: .*runs is not a folder"):
        BagWriter(tmp_path / "runs" / "acq", typestore=store)
    assert (tmp_path / "runs").read_text() == "not a folder"


# -- partial folders left by a writer that no longer runs -------------------------------------

WRITER_SCRIPT = """
import sys, time
sys.path.insert(0, {helpers!r})
from bridge_helpers import READINGS, READINGS_TYPE, readings
from rig_bridge.typestore import magbrake_typestore
from rig_bridge.writer import BagWriter
store = magbrake_typestore()
bag = BagWriter({path!r}, typestore=store, regenerable={regenerable}, chunk_bytes=1024).open()
bag.add_topic(READINGS, READINGS_TYPE)
for k in range(50):
    bag.write_message(READINGS, k, readings(store, k, k))
bag.flush_due(time.monotonic_ns() + 10**12)
print("ready", flush=True)
time.sleep(120)
"""


@contextlib.contextmanager
def writer_process(path: Path, *, regenerable: bool) -> Iterator[subprocess.Popen]:
    """A process with an open BagWriter on ``path``, killed (SIGKILL) when the block ends."""
    script = WRITER_SCRIPT.format(helpers=str(Path(__file__).parent), path=str(path),
                                  regenerable=regenerable)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert line == "ready\n", proc.communicate()[1]
        yield proc
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)


def test_stale_partial_of_a_killed_import_is_replaced(tmp_path, store) -> None:
    with writer_process(tmp_path / "bag", regenerable=True):
        pass  # killed: its partial stays behind
    assert (tmp_path / "bag.partial" / WRITER_RECORD).is_file()
    write_readings_bag(tmp_path / "bag", store, 7, regenerable=True)
    assert not (tmp_path / "bag.partial").exists()
    with open_bag(tmp_path / "bag") as bag:
        assert bag.topics()[0].count == 7


def test_partial_of_a_running_writer_is_refused(tmp_path, store) -> None:
    with writer_process(tmp_path / "bag", regenerable=True):
        before = sorted(p.name for p in (tmp_path / "bag.partial").rglob("*"))
        with pytest.raises(BagExistsError, match=r"bag\.partial exists already, not overwriting: "
                                                 r"a running writer holds it"):
            BagWriter(tmp_path / "bag", typestore=store, regenerable=True)
        assert sorted(p.name for p in (tmp_path / "bag.partial").rglob("*")) == before
    # in the same process too: a second writer on a target being written
    bag = BagWriter(tmp_path / "own", typestore=store, regenerable=True).open()
    with pytest.raises(BagExistsError, match="a running writer holds it"):
        BagWriter(tmp_path / "own", typestore=store, regenerable=True).open()
    bag.abort()


def test_partial_of_a_killed_recording_is_kept(tmp_path, store) -> None:
    with writer_process(tmp_path / "run", regenerable=False):
        pass
    with pytest.raises(BagExistsError, match=r"run\.partial exists already, not overwriting: "
                                             r"left by .* which no longer runs; get its data back "
                                             r"with `magbrake bag recover .*run\.partial`"):
        BagWriter(tmp_path / "run", typestore=store, regenerable=True)
    report = recover(tmp_path / "run.partial")
    assert report.messages == 50


def test_stale_partial_with_other_files_is_kept(tmp_path, store) -> None:
    with writer_process(tmp_path / "bag", regenerable=True):
        pass
    (tmp_path / "bag.partial" / "notes.txt").write_text("mine")
    with pytest.raises(BagExistsError, match="it holds files other than its writer's"):
        BagWriter(tmp_path / "bag", typestore=store, regenerable=True)
    assert (tmp_path / "bag.partial" / "notes.txt").read_text() == "mine"
