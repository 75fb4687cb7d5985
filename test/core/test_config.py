"""Configuration validation: every rule says where and what."""
import textwrap
import warnings

import pytest

from magbrake_sim import ConfigError, load_config
from magbrake_sim.config import (
    PACKAGE_DIR,
    DeprecatedKeyWarning,
    InductanceWarning,
    config_from_dict,
    paper_config_path,
)


def _write(tmp_path, text, name="rig.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_default_and_paper_presets_load():
    cfg = load_config(None)
    assert cfg.electromagnetic.model == "flux_map" and cfg.pads.count == 10
    with pytest.warns(InductanceWarning, match=r"1\.2 H disagrees with .* 0\.0109 H"):
        paper = load_config(paper_config_path())
    assert paper.electromagnetic.model == "literature"


def test_unknown_key_is_rejected_with_suggestion(tmp_path):
    path = _write(tmp_path, """
        pads:
          defaults:
            resistence_ohm: 4.5
    """)
    with pytest.raises(ConfigError, match=rf"{path}: pads\.defaults\.resistence_ohm: unknown key; "
                                          r"did you mean 'resistance_ohm'\?"):
        load_config(path)


def test_negative_resistance(tmp_path):
    path = _write(tmp_path, "pads: {defaults: {resistance_ohm: -1.0}}\n")
    with pytest.raises(ConfigError, match=r"pads\.defaults\.resistance_ohm: expected .*greater "
                                          r"than 0, found -1\.0"):
        load_config(path)


def test_zero_turns(tmp_path):
    path = _write(tmp_path, "pads: {defaults: {turns: 0}}\n")
    with pytest.raises(ConfigError, match=r"pads\.defaults\.turns: expected .*greater than or "
                                          r"equal to 1, found 0"):
        load_config(path)


def test_nan_is_rejected(tmp_path):
    path = _write(tmp_path, "circuit: {ammeter_resistance_ohm: .nan}\n")
    with pytest.raises(ConfigError, match=r"circuit\.ammeter_resistance_ohm: expected a finite "
                                          r"number, found nan"):
        load_config(path)


def test_wrong_type(tmp_path):
    path = _write(tmp_path, "pads: {count: ten}\n")
    with pytest.raises(ConfigError, match=r"pads\.count: expected a valid integer.*found 'ten'"):
        load_config(path)


def test_non_monotonic_bh_table(tmp_path):
    (tmp_path / "bh.csv").write_text("H_A_per_m,B_T\n0,0\n100,0.5\n90,0.7\n")
    path = _write(tmp_path, "electromagnetic: {model: magnetic_circuit, "
                            "magnetic_circuit: {core_bh_file: bh.csv}}\n")
    with pytest.raises(ConfigError, match=r"bh\.csv: line 4: expected H_A_per_m strictly "
                                          r"increasing, found 90\.0 after 100\.0"):
        from magbrake_sim import Rig
        Rig.from_config(path)


def test_non_monotonic_friction_table(tmp_path):
    path = _write(tmp_path, """
        mechanics:
          friction: {sliding_speed_m_s: [0.0, 0.1, 0.05], coefficient: [0.0, 0.2, 0.3]}
    """)
    with pytest.raises(ConfigError, match=r"mechanics\.friction: expected sliding_speed_m_s "
                                          r"strictly increasing"):
        load_config(path)


def test_missing_data_file(tmp_path):
    path = _write(tmp_path, "electromagnetic: {model: table, table: {file: nowhere.csv}}\n")
    with pytest.raises(ConfigError, match=r"electromagnetic\.table\.file: expected an existing "
                                          r"file, found 'nowhere\.csv'"):
        load_config(path)


def test_bh_tables_are_named_from_inside_the_package():
    cfg = load_config(None)
    mc = cfg.electromagnetic.magnetic_circuit
    for value in (mc.core_bh_file, mc.rail_bh_file):
        assert value.startswith("package:")
        assert cfg.data_path(value).parent == PACKAGE_DIR / "data"


def test_shared_prefix_still_reads_the_package_copy_with_a_warning(tmp_path):
    path = _write(tmp_path, """
        electromagnetic:
          magnetic_circuit: {core_bh_file: "shared:bh_m19_silicon_steel.csv"}
    """)
    with pytest.warns(DeprecatedKeyWarning,
                      match=rf"{path}: electromagnetic\.magnetic_circuit\.core_bh_file: "
                            r"'shared:bh_m19_silicon_steel\.csv' is deprecated, write "
                            r"'package:bh_m19_silicon_steel\.csv'"):
        cfg = load_config(path)
    core = cfg.data_path(cfg.electromagnetic.magnetic_circuit.core_bh_file)
    assert core == PACKAGE_DIR / "data" / "bh_m19_silicon_steel.csv"


def test_override_of_a_pad_that_does_not_exist(tmp_path):
    path = _write(tmp_path, "pads: {count: 3, overrides: [{pad: 4, resistance_ohm: 5.0}]}\n")
    with pytest.raises(ConfigError, match=r"pads\.overrides\[0\]\.pad: expected a pad number "
                                          r"from 1 to 3, found 4"):
        load_config(path)


def test_override_value_is_validated(tmp_path):
    path = _write(tmp_path, "pads: {count: 3, overrides: [{pad: 2, resistance_ohm: -5.0}]}\n")
    with pytest.raises(ConfigError, match=r"pads\.overrides\[0\]\.resistance_ohm: expected"):
        load_config(path)


def test_invalid_yaml_names_line(tmp_path):
    path = _write(tmp_path, "pads:\n  count: [1, 2\n")
    with pytest.raises(ConfigError, match=rf"{path}: not valid YAML at line \d+"):
        load_config(path)


def test_missing_file():
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read configuration"):
        load_config("nope.yaml")


def test_inductance_warning_only_beyond_ten_percent():
    base = {"pads": {"defaults": {"inductance_H": 0.0109}}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        config_from_dict(base)  # 0.0109 vs 0.01089: within 10 %
    with pytest.warns(InductanceWarning, match=r"pad 1: stated inductance_H = 0\.013 H"):
        config_from_dict({"pads": {"defaults": {"inductance_H": 0.013}}})


def test_supply_steps_must_increase(tmp_path):
    path = _write(tmp_path, """
        supply: {profile: steps, steps: [{t_s: 0.5, voltage_V: 20}, {t_s: 0.2, voltage_V: 10}]}
    """)
    with pytest.raises(ConfigError, match=r"supply: expected step times strictly increasing"):
        load_config(path)


def test_supply_csv_with_nan(tmp_path):
    (tmp_path / "v.csv").write_text("t_s,voltage_V\n0,24\n1,nan\n")
    path = _write(tmp_path, "supply: {profile: csv, csv_file: v.csv}\n")
    from magbrake_sim import Rig
    with pytest.raises(ConfigError, match=r"v\.csv: line 3: expected finite t_s and voltage_V"):
        Rig.from_config(path)


@pytest.mark.parametrize("section,typo,suggestion", [
    ("fem: {remesh_fracton: 0.3}", "fem.remesh_fracton", "remesh_fraction"),
    ("fem: {pad: {pole_heigth_m: 0.05}}", "fem.pad.pole_heigth_m", "pole_height_m"),
    ("fem: {mesh: {min_sise_m: 0.01}}", "fem.mesh.min_sise_m", "min_size_m"),
])
def test_fem_section_is_typed(tmp_path, section, typo, suggestion):
    path = _write(tmp_path, f"electromagnetic: {{{section}}}\n")
    with pytest.raises(ConfigError, match=rf"{path}: electromagnetic\.{typo}: unknown key; did "
                                          rf"you mean '{suggestion}'\?"):
        load_config(path)


def test_fem_values_are_validated(tmp_path):
    path = _write(tmp_path, "electromagnetic: {fem: {mesh: {growth_rate: 0.5}, "
                            "pose_derivatives: differences}}\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert (f"{path}: electromagnetic.fem.mesh.growth_rate: expected greater than 1"
            in str(info.value))
    assert "electromagnetic.fem.pose_derivatives: expected True, False or 'difference', found " \
           "'differences'" in str(info.value)


def test_flux_map_section_takes_no_keys(tmp_path):
    path = _write(tmp_path, "electromagnetic: {flux_map: {grid: 3}}\n")
    with pytest.raises(ConfigError, match=rf"{path}: electromagnetic\.flux_map\.grid: unknown "
                                          r"key \(takes no keys\)"):
        load_config(path)


def test_override_typo_names_the_pad_keys(tmp_path):
    path = _write(tmp_path, "pads: {overrides: [{pad: 1, resistence_ohm: 3.0}]}\n")
    with pytest.raises(ConfigError, match=r"pads\.overrides\[0\]\.resistence_ohm: unknown key; "
                                          r"did you mean 'resistance_ohm'\? \(allowed: "
                                          r"resistance_ohm, turns,"):
        load_config(path)


def test_fem_typo_is_a_clear_cli_error(tmp_path, capsys):
    """``magbrake simulate --model fem`` on a misspelt option: the message, no traceback."""
    from magbrake_sim.cli import main

    path = _write(tmp_path, "electromagnetic: {fem: {rtoll: 1.0e-6}}\n")
    assert main(["simulate", "--config", str(path), "--model", "fem", "--quiet",
                 "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert "electromagnetic.fem.rtoll: unknown key; did you mean 'rtol'?" in err
    assert "Traceback" not in err and not (tmp_path / "out").exists()
