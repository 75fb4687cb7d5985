"""Acquisition CSV -> bag: mapping, units, time base; every bad input named, nothing written."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from magbrake_sim.cli import main
from rig_bridge.csv_import import ColumnMap, CsvMapping, import_csv, load_mapping
from rig_bridge.errors import BagExistsError, CsvImportError
from rig_bridge.reader import open_bag
from rig_bridge.topics import ACTUATOR_COMMAND, INSTRUMENTS, SUPPLY_COMMAND

HEADER = "t_ms,I,U,F1,gap_mm,pull_kN,Uset\n"


def write_csv(path: Path, rows: list[str], header: str = HEADER) -> Path:
    path.write_text(header + "".join(r + "\n" for r in rows))
    return path


def mapping(**kw) -> CsvMapping:
    fields = {
        "ammeter_current_a": ColumnMap(["I"], "A"),
        "supply_voltage_v": ColumnMap(["U"], "V"),
        "load_cell_force_n": ColumnMap(["F1"], "kN"),
        "displacement_m": ColumnMap(["gap_mm"], "mm"),
        "actuator_force_n": ColumnMap(["pull_kN"], "kN"),
        "supply_command_v": ColumnMap(["Uset"], "V"),
    }
    base = dict(time_column="t_ms", time_unit="ms", pads=10, fields=fields)
    base.update(kw)
    return CsvMapping(**base)


ROWS = ["0,50.0,24,0.5,0.0,1.0,24", "1,50.1,24,0.6,0.1,1.5,24", "2.5,50.2,24,0.7,0.2,2.0,24"]


@pytest.mark.parametrize(
    ("base", "start_ns", "expected_ns"),
    [("relative", 5_000_000_000, [5_000_000_000, 5_001_000_000, 5_002_500_000]),
     ("absolute", 0, [0, 1_000_000, 2_500_000])],
)
def test_import_maps_columns_units_and_time(tmp_path, base, start_ns, expected_ns) -> None:
    csv = write_csv(tmp_path / "acq.csv", ROWS)
    counts = import_csv(csv, tmp_path / "bag", mapping(time_base=base, start_ns=start_ns))
    assert counts == {INSTRUMENTS.name: 3, SUPPLY_COMMAND.name: 3, ACTUATOR_COMMAND.name: 3}
    with open_bag(tmp_path / "bag") as bag:
        got = [(c.topic, t, bag.deserialize(raw, c.msgtype)) for c, t, raw in bag.messages()]
        assert bag.custom_data["source_file"] == "acq.csv"
    readings = [(t, m) for topic, t, m in got if topic == INSTRUMENTS.name]
    assert [t for t, _ in readings] == expected_ns
    t, last = readings[-1]
    assert last.ammeter_current_a == pytest.approx(50.2)
    assert last.load_cell_force_n[0] == pytest.approx(700.0)  # 0.7 kN
    assert np.isnan(last.load_cell_force_n[1:]).all()  # pads without a load cell: not measured
    assert last.displacement_m[0] == pytest.approx(2e-4)  # 0.2 mm
    assert last.header.stamp.sec * 10**9 + last.header.stamp.nanosec == t
    act = [m for topic, _, m in got if topic == ACTUATOR_COMMAND.name][-1]
    assert act.force_n.tolist() == pytest.approx([2000.0] + [0.0] * 9)


def test_seconds_time_unit_and_mapping_file(tmp_path) -> None:
    csv = write_csv(tmp_path / "a.csv", ["0.000,1", "0.001,2"], header="time,I\n")
    yml = tmp_path / "map.yaml"
    yml.write_text("time: {column: time, unit: s}\npads: 2\n"
                   "fields:\n  ammeter_current_a: {column: I, unit: mA}\n")
    import_csv(csv, tmp_path / "bag", load_mapping(yml))
    with open_bag(tmp_path / "bag") as bag:
        msgs = [(t, bag.deserialize(raw, c.msgtype)) for c, t, raw in bag.messages()]
    assert [t for t, _ in msgs] == [0, 1_000_000]
    assert msgs[1][1].ammeter_current_a == pytest.approx(2e-3)
    assert len(msgs[1][1].load_cell_force_n) == 2


def test_missing_column(tmp_path) -> None:
    csv = write_csv(tmp_path / "acq.csv", ["0,1"], header="t_ms,I\n")
    with pytest.raises(CsvImportError, match=r"acq\.csv: column 'U' \(mapped to supply_voltage_v\) "
                                             r"not found; the header has: t_ms, I"):
        import_csv(csv, tmp_path / "bag", mapping())
    assert not (tmp_path / "bag").exists()


def test_non_monotonic_time(tmp_path) -> None:
    csv = write_csv(tmp_path / "acq.csv", [ROWS[0], ROWS[2], ROWS[1]])
    with pytest.raises(CsvImportError, match=r"acq\.csv: line 4: time 1 ms does not increase "
                                             r"\(previous 2\.5\)"):
        import_csv(csv, tmp_path / "bag", mapping())
    assert not (tmp_path / "bag").exists() and not (tmp_path / "bag.partial").exists()


@pytest.mark.parametrize("cell", ["nan", "NaN", "", "n/a"])
def test_nan_or_missing_value(tmp_path, cell) -> None:
    csv = write_csv(tmp_path / "acq.csv", [ROWS[0], f"1,{cell},24,0.6,0.1,1.5,24"])
    with pytest.raises(CsvImportError, match=r"acq\.csv: line 3, column 'I': "):
        import_csv(csv, tmp_path / "bag", mapping())
    assert not (tmp_path / "bag").exists()


def test_bad_unit_is_listed(tmp_path) -> None:
    csv = write_csv(tmp_path / "acq.csv", ROWS)
    bad = mapping()
    bad.fields["load_cell_force_n"] = ColumnMap(["F1"], "lbf")
    with pytest.raises(CsvImportError, match=r"unit 'lbf'; allowed: N, daN, kN"):
        import_csv(csv, tmp_path / "bag", bad)


def test_existing_output_is_not_overwritten(tmp_path) -> None:
    csv = write_csv(tmp_path / "acq.csv", ROWS)
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagExistsError, match="exists already, not overwriting"):
        import_csv(csv, tmp_path / "bag", mapping())


def test_command_line(tmp_path, capsys) -> None:
    csv = write_csv(tmp_path / "acq.csv", ROWS)
    args = ["bag", "import-csv", str(csv), "--out", str(tmp_path / "bag"), "--time-column", "t_ms",
            "--time-unit", "ms", "--column", "ammeter_current_a=I", "--column",
            "load_cell_force_n=F1:kN", "--pads", "10"]
    assert main(args) == 0
    assert "wrote 3 messages" in capsys.readouterr().out
    assert main(args) == 1  # second time: the bag exists
    assert "exists already, not overwriting" in capsys.readouterr().err
