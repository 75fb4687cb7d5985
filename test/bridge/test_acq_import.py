"""Acquisition exports other than CSV (MATLAB .mat, NI TDMS) -> bag, with the CSV's mapping;
the bag read back by independent readers; an import killed or stopped mid-way."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from nptdms import ChannelObject, TdmsWriter

from magbrake_sim.cli import main
from rig_bridge.acquisition import AcquisitionError, ColumnMap, Mapping, import_acquisition
from rig_bridge.errors import CsvImportError
from rig_bridge.reader import open_bag
from rig_bridge.topics import ACTUATOR_COMMAND, INSTRUMENTS
from rig_bridge.writer import WRITER_RECORD

ROWS = 50
RNG = np.random.default_rng(7)
T_S = np.arange(ROWS) * 1e-3  # 1 kHz
CURRENT_MA = 50_000.0 + RNG.normal(0.0, 100.0, ROWS)
LOAD_KN = (0.5 + RNG.random((ROWS, 2))).T  # two pads
GAP_MM = RNG.random(ROWS)
PULL_KN = np.linspace(0.0, 3.0, ROWS)


def mapping(time_column: str = "t") -> Mapping:
    return Mapping(time_column=time_column, time_unit="s", pads=4, fields={
        "ammeter_current_a": ColumnMap(["I"], "mA"),
        "load_cell_force_n": ColumnMap(["F1", "F2"], "kN"),
        "displacement_m": ColumnMap(["gap"], "mm"),
        "actuator_force_n": ColumnMap(["pull"], "kN"),
    })


def channels() -> dict[str, np.ndarray]:
    return {"t": T_S, "I": CURRENT_MA, "F1": LOAD_KN[0], "F2": LOAD_KN[1], "gap": GAP_MM,
            "pull": PULL_KN}


def read_back(bag_path: Path) -> tuple[list[int], list, list]:
    with open_bag(bag_path) as bag:
        got = [(c.topic, t, bag.deserialize(raw, c.msgtype)) for c, t, raw in bag.messages()]
    readings = [(t, m) for topic, t, m in got if topic == INSTRUMENTS.name]
    actuator = [m for topic, _, m in got if topic == ACTUATOR_COMMAND.name]
    return [t for t, _ in readings], [m for _, m in readings], actuator


def assert_written_values(bag_path: Path, start_ns: int = 0) -> None:
    """Every message carries the written value converted to SI, at the written time."""
    stamps, readings, actuator = read_back(bag_path)
    assert stamps == [start_ns + k * 1_000_000 for k in range(ROWS)]
    current = np.array([m.ammeter_current_a for m in readings])
    np.testing.assert_allclose(current, CURRENT_MA * 1e-3, rtol=1e-12)
    load = np.array([m.load_cell_force_n for m in readings])
    np.testing.assert_allclose(load[:, :2], LOAD_KN.T * 1e3, rtol=1e-12)
    assert np.isnan(load[:, 2:]).all()
    gap = np.array([m.displacement_m[0] for m in readings])
    np.testing.assert_allclose(gap, GAP_MM * 1e-3, rtol=1e-12)
    pull = np.array([m.force_n[0] for m in actuator])
    np.testing.assert_allclose(pull, PULL_KN * 1e3, rtol=1e-12)


# -- MATLAB ---------------------------------------------------------------------------------

@pytest.mark.parametrize(("fmt", "compress"), [("5", False), ("5", True), ("4", False)],
                         ids=["v5", "v7-compressed", "v4"])
def test_mat_variables(tmp_path, fmt, compress) -> None:
    path = tmp_path / "acq.mat"
    scipy.io.savemat(path, channels(), format=fmt, do_compression=compress)
    counts = import_acquisition(path, tmp_path / "bag", mapping())
    assert counts == {INSTRUMENTS.name: ROWS, ACTUATOR_COMMAND.name: ROWS}
    assert_written_values(tmp_path / "bag")
    with open_bag(tmp_path / "bag") as bag:
        assert bag.custom_data["source"] == "import-mat"


def test_mat_struct_fields_and_column_vectors(tmp_path) -> None:
    """save('acq.mat', 'acq') of a struct whose fields are N x 1 columns (MATLAB's usual)."""
    path = tmp_path / "acq.mat"
    struct = {name: values.reshape(-1, 1) for name, values in channels().items()}
    scipy.io.savemat(path, {"acq": struct}, do_compression=True)
    import_acquisition(path, tmp_path / "bare", mapping())  # one struct: bare field names
    assert_written_values(tmp_path / "bare")
    dotted = mapping("acq.t")
    for cmap in dotted.fields.values():
        cmap.columns = [f"acq.{c}" for c in cmap.columns]
    import_acquisition(path, tmp_path / "dotted", dotted)
    assert_written_values(tmp_path / "dotted")


def test_mat_errors_name_the_file(tmp_path) -> None:
    path = tmp_path / "acq.mat"
    data = channels()
    data["I"] = data["I"][:-1]
    scipy.io.savemat(path, data)
    with pytest.raises(AcquisitionError, match=r"acq\.mat: the mapped columns differ in length "
                                               r"\(t 50, I 49,"):
        import_acquisition(path, tmp_path / "bag", mapping())
    scipy.io.savemat(path, {"t": T_S, "I": np.ones((ROWS, 3))})
    m = Mapping(time_column="t", fields={"ammeter_current_a": ColumnMap(["I"], "A")})
    with pytest.raises(AcquisitionError, match=r"acq\.mat: 'I' is a 50x3 float64 array, not a "
                                               r"vector of samples"):
        import_acquisition(path, tmp_path / "bag", m)
    scipy.io.savemat(path, {"t": T_S, "U": T_S})
    with pytest.raises(AcquisitionError, match=r"acq\.mat: variable 'I' \(mapped to "
                                               r"ammeter_current_a\) not found; the file has: "
                                               r"t, U"):
        import_acquisition(path, tmp_path / "bag", m)
    path.write_bytes(b"not a MATLAB file at all" * 8)
    with pytest.raises(AcquisitionError, match=r"acq\.mat: not a MATLAB file"):
        import_acquisition(path, tmp_path / "bag", m)
    scipy.io.savemat(path, channels(), do_compression=True)
    path.write_bytes(path.read_bytes()[:300])  # truncated copy
    with pytest.raises(AcquisitionError, match=r"acq\.mat: cannot read the MATLAB file"):
        import_acquisition(path, tmp_path / "bag", m)
    assert not (tmp_path / "bag").exists() and not (tmp_path / "bag.partial").exists()
    assert issubclass(AcquisitionError, CsvImportError)  # one family for every format


def test_mat_v73_needs_h5py(tmp_path, monkeypatch) -> None:
    """A v7.3 header (HDF5 container): without h5py, an error that says what to do."""
    monkeypatch.setitem(sys.modules, "h5py", None)  # as if not installed
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5"
    path = tmp_path / "acq.mat"
    path.write_bytes(header.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM" + b"\0" * 512)
    m = Mapping(time_column="t", fields={"ammeter_current_a": ColumnMap(["I"], "A")})
    with pytest.raises(AcquisitionError, match=r"acq\.mat: a MATLAB v7\.3 \(HDF5\) file; reading "
                                               r"it needs h5py, which is not installed"):
        import_acquisition(path, tmp_path / "bag", m)


def test_mat_v73_with_h5py(tmp_path) -> None:
    """v7.3 is HDF5 behind a 512-byte MAT header, arrays stored transposed: read with h5py
    where it is installed (it is not a dependency)."""
    h5py = pytest.importorskip("h5py")
    path = tmp_path / "acq.mat"
    with h5py.File(path, "w", userblock_size=512) as f:
        group = f.create_group("acq")
        group.attrs["MATLAB_class"] = np.bytes_("struct")
        for name, values in channels().items():
            group.create_dataset(name, data=values.reshape(1, -1))  # MATLAB's N x 1 column
            group[name].attrs["MATLAB_class"] = np.bytes_("double")
        f.create_dataset("label", data=np.frombuffer(b"r\0u\0n\0", dtype=np.uint16))
        f["label"].attrs["MATLAB_class"] = np.bytes_("char")
        f.create_group("#refs#").create_dataset("a", data=np.zeros(2))  # MATLAB's own store
    with path.open("r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116, b" ") + b"\0" * 8
                + b"\x00\x02IM")
    dotted = mapping("acq.t")
    for cmap in dotted.fields.values():
        cmap.columns = [f"acq.{c}" for c in cmap.columns]
    import_acquisition(path, tmp_path / "bag", dotted)
    assert_written_values(tmp_path / "bag")
    m = Mapping(time_column="acq.t", fields={"ammeter_current_a": ColumnMap(["label"], "A")})
    with pytest.raises(AcquisitionError, match=r"acq\.mat: 'label' is text, not a vector"):
        import_acquisition(path, tmp_path / "bag2", m)
    m.fields["ammeter_current_a"] = ColumnMap(["I"], "A")
    with pytest.raises(AcquisitionError, match=r"acq\.mat: variable 'I' \(mapped to "
                                               r"ammeter_current_a\) not found; the file has: "
                                               r"acq\.F1, acq\.F2, acq\.I, acq\.gap, "
                                               r"acq\.pull, acq\.t\.$"):  # HDF5's name order
        import_acquisition(path, tmp_path / "bag2", m)


# -- TDMS -----------------------------------------------------------------------------------

def write_tdms(path: Path, *, units: dict[str, str] | None = None, with_time: bool = True,
               waveform: bool = False) -> Path:
    units = units if units is not None else {"I": "mA", "F1": "kN", "F2": "kN", "gap": "mm",
                                             "pull": "kN", "t": "s"}
    objects = []
    for name, values in channels().items():
        if name == "t" and not with_time:
            continue
        props = {"unit_string": units[name]} if name in units else {}
        if waveform:
            props.update(wf_increment=1e-3, wf_start_offset=0.0)
        objects.append(ChannelObject("acq", name, values, properties=props))
    with TdmsWriter(path) as writer:
        writer.write_segment(objects[:3])  # two segments, as a streaming logger writes them
        writer.write_segment(objects[3:])
    return path


def test_tdms_channels_with_units(tmp_path) -> None:
    path = write_tdms(tmp_path / "acq.tdms")
    counts = import_acquisition(path, tmp_path / "bag", mapping())
    assert counts == {INSTRUMENTS.name: ROWS, ACTUATOR_COMMAND.name: ROWS}
    assert_written_values(tmp_path / "bag")
    qualified = mapping("acq/t")
    qualified.fields["ammeter_current_a"] = ColumnMap(["acq/I"], "mA")
    import_acquisition(path, tmp_path / "qualified", qualified)
    assert_written_values(tmp_path / "qualified")


def test_tdms_waveform_time_track(tmp_path) -> None:
    """No time channel: the waveform's increment gives the time."""
    path = write_tdms(tmp_path / "acq.tdms", with_time=False, waveform=True)
    import_acquisition(path, tmp_path / "bag", mapping())
    assert_written_values(tmp_path / "bag")
    plain = write_tdms(tmp_path / "plain.tdms", with_time=False)
    with pytest.raises(AcquisitionError, match=r"plain\.tdms: channel 't' \(mapped to time\) not "
                                               r"found; the file has: I, F1, .*no waveform"):
        import_acquisition(plain, tmp_path / "bag2", mapping())


def test_tdms_timestamp_channel_gives_exact_unix_time(tmp_path) -> None:
    start = np.datetime64("2026-12-16T10:00:00.123456", "us")
    stamps = start + np.arange(ROWS) * np.timedelta64(1000, "us")
    path = tmp_path / "acq.tdms"
    with TdmsWriter(path) as writer:
        writer.write_segment([ChannelObject("acq", "t", stamps),
                              ChannelObject("acq", "I", CURRENT_MA)])
    m = Mapping(time_column="t", time_base="absolute",
                fields={"ammeter_current_a": ColumnMap(["I"], "mA")})
    import_acquisition(path, tmp_path / "bag", m)
    start_ns = int(start.astype("datetime64[ns]").astype(np.int64))
    assert read_back(tmp_path / "bag")[0] == [start_ns + k * 1_000_000 for k in range(ROWS)]
    m.time_unit = "ms"
    with pytest.raises(AcquisitionError, match=r"acq\.tdms: column 't' is in s \(the file says "
                                               r"so\), the mapping reads it as ms; give the unit "
                                               r"with --time-unit"):
        import_acquisition(path, tmp_path / "bag2", m)


def test_tdms_unit_disagreeing_with_the_mapping(tmp_path) -> None:
    path = write_tdms(tmp_path / "acq.tdms", units={"I": "A"})
    with pytest.raises(AcquisitionError, match=r"acq\.tdms: column 'I' is in A \(the file says "
                                               r"so\), the mapping reads it as mA"):
        import_acquisition(path, tmp_path / "bag", mapping())
    assert not (tmp_path / "bag").exists()


def test_tdms_bad_file(tmp_path) -> None:
    path = tmp_path / "acq.tdms"
    path.write_bytes(b"this is not TDMS" * 10)
    with pytest.raises(AcquisitionError, match=r"acq\.tdms: not a readable TDMS file"):
        import_acquisition(path, tmp_path / "bag", mapping())
    path.write_bytes(b"")
    with pytest.raises(AcquisitionError, match=r"acq\.tdms: channel 'I' \(mapped to "
                                               r"ammeter_current_a\) not found; the file has: "
                                               r"nothing"):
        import_acquisition(path, tmp_path / "bag", mapping())


# -- command line and independent readers ---------------------------------------------------

CLI_COLUMNS = ["--time-column", "t", "--pads", "4", "--column", "ammeter_current_a=I:mA",
               "--column", "load_cell_force_n=F1,F2:kN", "--column", "displacement_m=gap:mm",
               "--column", "actuator_force_n=pull:kN"]


@pytest.mark.parametrize("suffix", [".mat", ".tdms"])
def test_command_line_by_suffix_and_independent_readers(tmp_path, capsys, suffix) -> None:
    path = tmp_path / f"acq{suffix}"
    if suffix == ".mat":
        scipy.io.savemat(path, channels())
    else:
        write_tdms(path)
    out = tmp_path / "runs" / "acq"  # missing parent
    assert main(["bag", "import", str(path), "--out", str(out), *CLI_COLUMNS]) == 0
    assert f"wrote {2 * ROWS} messages" in capsys.readouterr().out
    assert_written_values(out)
    # rosbags' AnyReader, with the types embedded in the bag
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as reader:
        conns = [c for c in reader.connections if c.topic == INSTRUMENTS.name]
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)]
    np.testing.assert_allclose([m.ammeter_current_a for m in msgs], CURRENT_MA * 1e-3)
    # the mcap library with its ROS 2 decoder
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (mcap_file,) = out.glob("*.mcap")
    with mcap_file.open("rb") as f:
        decoded = [(ch.topic, msg.log_time, m) for _, ch, msg, m in
                   make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    load = [m.load_cell_force_n[1] for topic, _, m in decoded if topic == INSTRUMENTS.name]
    np.testing.assert_allclose(load, LOAD_KN[1] * 1e3)
    assert [t for topic, t, _ in decoded if topic == ACTUATOR_COMMAND.name] == \
        [k * 1_000_000 for k in range(ROWS)]
    assert main(["bag", "info", str(out)]) == 0
    info = capsys.readouterr().out
    assert INSTRUMENTS.name in info and str(ROWS) in info


def test_command_line_bad_input_is_one_line(tmp_path, capsys) -> None:
    path = tmp_path / "acq.tdms"
    path.write_bytes(b"garbage" * 20)
    assert main(["bag", "import", str(path), "--out", str(tmp_path / "bag"), *CLI_COLUMNS]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"magbrake: error: {path}: not a readable")
    assert main(["bag", "import", str(path), "--out", str(tmp_path / "bag"), "--delimiter", ";",
                 *CLI_COLUMNS]) == 1
    err = capsys.readouterr().err
    assert "--delimiter: options of CSV files, but this file is read as tdms" in err
    assert not (tmp_path / "bag").exists() and not (tmp_path / "bag.partial").exists()


# -- an import stopped mid-way --------------------------------------------------------------

BIG_ROWS = 150_000


def _big_csv(path: Path) -> Path:
    t = np.arange(BIG_ROWS) * 1e-3
    lines = [f"{a:.3f};{50 + (k % 1000) * 1e-3:.3f};24,5" for k, a in enumerate(t)]
    path.write_text("time;I;U\n" + "\n".join(line.replace(".", ",", 2) for line in lines) + "\n")
    return path


def _start_import(src: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "magbrake_sim.cli", "bag", "import", str(src), "--out", str(out),
         "--decimal", ",", "--column", "ammeter_current_a=I", "--column", "supply_voltage_v=U"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _wait_for_written_chunk(proc: subprocess.Popen, partial: Path, timeout_s: float = 60.0) -> None:
    """Until the import has flushed messages into its partial bag (mid-way)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"import ended before it was stopped: {proc.communicate()}"
        found = list(partial.glob("*/*.mcap"))
        if found and found[0].stat().st_size > 64 * 1024:
            return
        time.sleep(0.005)
    raise AssertionError("the import wrote nothing in time")


@pytest.fixture
def big_csv(tmp_path) -> Path:
    return _big_csv(tmp_path / "big.csv")


@pytest.mark.slow
def test_killed_import_does_not_block_the_next(tmp_path, big_csv) -> None:
    out = tmp_path / "bag"
    partial = tmp_path / "bag.partial"
    proc = _start_import(big_csv, out)
    try:
        _wait_for_written_chunk(proc, partial)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert (partial / WRITER_RECORD).is_file() and not out.exists()  # what the kill left
    assert main(["bag", "import", str(big_csv), "--out", str(out), "--decimal", ",",
                 "--column", "ammeter_current_a=I", "--column", "supply_voltage_v=U"]) == 0
    assert not partial.exists()
    with open_bag(out) as bag:
        (topic,) = bag.topics()
        assert topic.count == BIG_ROWS
        last = None
        for conn, t_ns, raw in bag.messages():
            last = (t_ns, raw, conn)
        msg = bag.deserialize(last[1], last[2].msgtype)
    assert last[0] == (BIG_ROWS - 1) * 1_000_000 and msg.sequence == BIG_ROWS - 1
    assert msg.ammeter_current_a == pytest.approx(50.999) and msg.supply_voltage_v == 24.5


@pytest.mark.slow
def test_sigterm_stops_the_import_and_cleans_up(tmp_path, big_csv) -> None:
    out = tmp_path / "runs" / "bag"
    proc = _start_import(big_csv, out)
    try:
        _wait_for_written_chunk(proc, tmp_path / "runs" / "bag.partial")
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 128 + signal.SIGTERM
    assert err.strip().splitlines() == [
        f"magbrake: error: {big_csv}: import stopped by SIGTERM; nothing written to {out}"]
    assert list(tmp_path.iterdir()) == [big_csv]  # no bag, no partial, no created parent
