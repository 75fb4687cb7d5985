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


# -- delimiters, decimal commas, encodings, comments ----------------------------------------

GERMAN = "Zeit_ms;Strom_A;Kraft_kN\n0;50,25;0,5\n1;50,5;0,625\n2,5;51;1,0\n"


def german(current_column: str = "Strom_A") -> CsvMapping:
    return CsvMapping(time_column="Zeit_ms", time_unit="ms", pads=2, fields={
        "ammeter_current_a": ColumnMap([current_column], "A"),
        "load_cell_force_n": ColumnMap(["Kraft_kN"], "kN")})


def read_readings(path: Path) -> list[tuple[int, object]]:
    with open_bag(path) as bag:
        return [(t, bag.deserialize(raw, c.msgtype)) for c, t, raw in bag.messages()]


def assert_german_values(path: Path) -> None:
    msgs = read_readings(path)
    assert [t for t, _ in msgs] == [0, 1_000_000, 2_500_000]
    assert [m.ammeter_current_a for _, m in msgs] == [50.25, 50.5, 51.0]
    assert [m.load_cell_force_n[0] for _, m in msgs] == [500.0, 625.0, 1000.0]


@pytest.mark.parametrize("delimiter", [None, ";"], ids=["sniffed", "given"])
def test_semicolons_and_decimal_commas(tmp_path, delimiter) -> None:
    csv = tmp_path / "pruefstand.csv"
    csv.write_text(GERMAN, encoding="utf-8")
    import_csv(csv, tmp_path / "bag", german(), delimiter=delimiter, decimal=",")
    assert_german_values(tmp_path / "bag")


def test_decimal_comma_without_the_option_is_named(tmp_path) -> None:
    csv = tmp_path / "pruefstand.csv"
    csv.write_text(GERMAN, encoding="utf-8")
    with pytest.raises(CsvImportError, match=r"pruefstand\.csv: line 4, column 'Zeit_ms': not a "
                                             r"number \('2,5'\); for decimal commas give "
                                             r"--decimal ,"):
        import_csv(csv, tmp_path / "bag", german())
    csv.write_text(GERMAN.replace("50,5", "1.050,5"), encoding="utf-8")
    with pytest.raises(CsvImportError, match=r"line 3, column 'Strom_A': not a number "
                                             r"\('1\.050,5'\); with --decimal , a '\.'"):
        import_csv(csv, tmp_path / "bag", german(), decimal=",")


def test_delimiter_that_splits_header_and_rows_alike(tmp_path) -> None:
    """A comma in a column name: ',' and ';' both split the header in two; only ';' the rows."""
    csv = tmp_path / "acq.csv"
    csv.write_text("t_ms;Strom, DC\n0;50.5\n1;51.5\n")
    import_csv(csv, tmp_path / "bag", CsvMapping(time_column="t_ms", time_unit="ms", fields={
        "ammeter_current_a": ColumnMap(["Strom, DC"], "A")}))
    assert [m.ammeter_current_a for _, m in read_readings(tmp_path / "bag")] == [50.5, 51.5]


def test_tab_delimited(tmp_path) -> None:
    csv = tmp_path / "acq.tsv"
    csv.write_text(GERMAN.replace(";", "\t").replace(",", "."), encoding="utf-8")
    import_csv(csv, tmp_path / "sniffed", german())
    assert_german_values(tmp_path / "sniffed")
    import_csv(csv, tmp_path / "given", german(), delimiter="\t")
    assert_german_values(tmp_path / "given")


UMLAUT = GERMAN.replace("Strom_A", "Strom_Ä")  # a header only right if decoded right


@pytest.mark.parametrize(("encoded", "forced"), [
    ("\ufeff".encode("utf-8") + UMLAUT.encode("utf-8"), None),
    (UMLAUT.encode("utf-16"), None),  # with BOM, native order
    ("\ufeff".encode("utf-16-be") + UMLAUT.encode("utf-16-be"), None),
    (UMLAUT.encode("utf-16-le"), None),  # no BOM: recognised by the zero bytes
    (UMLAUT.encode("cp1252"), "cp1252"),
    ("\ufeff".encode("utf-8") + UMLAUT.encode("utf-8"), "utf-8"),  # forced, BOM still dropped
], ids=["utf8-bom", "utf16-bom", "utf16be-bom", "utf16le-no-bom", "cp1252-forced",
        "utf8-forced-bom"])
def test_encodings(tmp_path, encoded, forced) -> None:
    csv = tmp_path / "acq.csv"
    csv.write_bytes(encoded)
    import_csv(csv, tmp_path / "bag", german("Strom_Ä"), decimal=",", encoding=forced)
    assert_german_values(tmp_path / "bag")


def test_undecodable_text_names_the_option(tmp_path) -> None:
    csv = tmp_path / "acq.csv"
    csv.write_bytes(UMLAUT.encode("cp1252"))
    with pytest.raises(CsvImportError, match=r"acq\.csv: not utf-8 text \(byte 0xc4 at offset "
                                             r"\d+\); give its encoding with --encoding"):
        import_csv(csv, tmp_path / "bag", german(), decimal=",")
    with pytest.raises(CsvImportError, match=r"acq\.csv: unknown encoding 'klingon'"):
        import_csv(csv, tmp_path / "bag", german(), encoding="klingon")


def test_comment_lines_before_the_header(tmp_path) -> None:
    csv = tmp_path / "acq.csv"
    csv.write_text("# Pruefstand 3, Magnetschienenbremse\n# operator: \"K. M.\", 2 pads\n\n"
                   + GERMAN.replace("\n1;", "\n# pause\n1;"), encoding="utf-8")
    import_csv(csv, tmp_path / "bag", german(), decimal=",")
    assert_german_values(tmp_path / "bag")
    csv.write_text(csv.read_text().replace("51;", "x;"), encoding="utf-8")
    with pytest.raises(CsvImportError, match=r"acq\.csv: line 8, column 'Strom_A': not a number "
                                             r"\('x'\)\.$"):  # numbered as in the file
        import_csv(csv, tmp_path / "bag2", german(), decimal=",")


def test_commented_out_header_and_unknown_delimiter(tmp_path) -> None:
    csv = tmp_path / "acq.csv"
    csv.write_text("# t_ms,I\n0,1\n1,2\n")
    with pytest.raises(CsvImportError, match=r"acq\.csv: column 't_ms' \(mapped to time\) not "
                                             r"found; the header has: 0, 1\. \(the first line "
                                             r"holds numbers: is the header missing, or "
                                             r"commented out by '#'\?\)"):
        import_csv(csv, tmp_path / "bag", mapping())
    csv.write_text("t_ms I\n0 1\n")
    with pytest.raises(CsvImportError, match=r"acq\.csv: cannot tell the delimiter \(tried ',', "
                                             r"';', tab: none splits the header\); give it with "
                                             r"--delimiter"):
        import_csv(csv, tmp_path / "bag", mapping())


def test_unparsable_text(tmp_path) -> None:
    csv = tmp_path / "acq.csv"
    csv.write_text('t_ms,I\n0,"' + "x" * 200_000 + '"\n')
    with pytest.raises(CsvImportError, match=r"acq\.csv: not a readable CSV file \(field larger "
                                             r"than field limit"):
        import_csv(csv, tmp_path / "bag", mapping())


def test_command_line_options_and_missing_parent_folders(tmp_path, capsys) -> None:
    csv = tmp_path / "pruefstand.csv"
    csv.write_bytes(GERMAN.encode("utf-16"))
    out = tmp_path / "a" / "b" / "c"
    args = ["bag", "import-csv", str(csv), "--out", str(out), "--delimiter", ";", "--decimal",
            ",", "--time-column", "Zeit_ms", "--time-unit", "ms", "--pads", "2",
            "--column", "ammeter_current_a=Strom_A", "--column", "load_cell_force_n=Kraft_kN:kN"]
    assert main(args) == 0
    assert "wrote 3 messages" in capsys.readouterr().out
    assert_german_values(out)
    assert main(args) == 1  # never overwritten
    assert "c exists already, not overwriting" in capsys.readouterr().err
    assert main([*args[:4], str(tmp_path / "tab"), "--delimiter", "tab", *args[7:]]) == 1
    err = capsys.readouterr().err  # a tab is not this file's delimiter: the header is one column
    assert err.count("\n") == 1 and "column 'Zeit_ms' (mapped to time) not found" in err
    assert not (tmp_path / "tab").exists() and not (tmp_path / "tab.partial").exists()
    for bad, message in ((["--column", "ammeter_current_a"], "--column 'ammeter_current_a': "
                           "expected FIELD=COL[,COL...][:UNIT]"),
                         (["--format", "mat"], "--delimiter, --decimal: options of CSV "
                                                "files, but this file is read as mat")):
        assert main([*args[:4], str(tmp_path / "bad"), *args[5:], *bad]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"magbrake: error: {csv}: {message}")
    assert not (tmp_path / "bad").exists()
