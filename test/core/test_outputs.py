"""Writing a run's results: timeseries.csv, summary.json, plot.png (magbrake_sim.outputs)."""
import json
import os
import stat

import numpy as np
import pytest

from magbrake_sim import simulate
from magbrake_sim.outputs import write_json

FILES = ["plot.png", "summary.json", "timeseries.csv"]


@pytest.fixture(scope="module")
def short_run(default_cfg):
    cfg = default_cfg.with_changes(**{"pads.count": 1, "electromagnetic.model": "lumped"})
    return simulate(cfg, duration_s=0.01)


@pytest.fixture
def umask():
    """Sets a umask for the test and restores the previous one."""
    previous = os.umask(0o022)
    yield os.umask
    os.umask(previous)


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_outputs_get_the_users_permissions(tmp_path, short_run, umask, mask):
    """Every output file gets 0666 less the umask, as a file written with open() would."""
    umask(mask)
    paths = short_run.write(tmp_path / "run")
    write_json(tmp_path / "run" / "compare.json", {"a": 1})
    for path in [*paths.values(), tmp_path / "run" / "compare.json"]:
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o666 & ~mask, path


def test_outputs_are_complete_and_leave_no_temporary_file(tmp_path, short_run):
    out = tmp_path / "run"
    short_run.write(out)
    short_run.write(out)  # a second write replaces the files in place
    assert sorted(p.name for p in out.iterdir()) == FILES
    assert (out / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sim_time_s"] == pytest.approx(short_run.summary["sim_time_s"])
    data = np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 2], short_run.timeseries["ammeter_current_A"], rtol=1e-8)


def test_a_failed_write_leaves_the_previous_file(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"run": 1})
    with pytest.raises(TypeError):
        write_json(path, {"run": object()})  # not serialisable: fails half-way
    assert json.loads(path.read_text()) == {"run": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def test_summary_json_is_strict_json_for_numpy_values(tmp_path):
    path = tmp_path / "summary.json"
    write_json(path, {"nan": np.float64("nan"), "inf": float("inf"), "flag": np.bool_(True),
                      "count": np.int64(3), "array": np.array([1.5, np.nan]),
                      "nested": [{"x": np.float32(0.5)}]})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"nan": None, "inf": None, "flag": True, "count": 3,
                                "array": [1.5, None], "nested": [{"x": 0.5}]}
