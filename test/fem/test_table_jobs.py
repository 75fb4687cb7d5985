"""``magbrake fem table --jobs N`` and ``--scheduler``: the same maps whatever runs the solves,
each finished solve cached on disk (atomically), an interrupted run resumed from its cache."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from magbrake_sim.cli import main
from magbrake_sim.fem import PadGeometry
from magbrake_sim.fem import tables as T

IN_LOOP_PAD = PadGeometry(min_size_m=0.01, max_size_m=0.06, growth_rate=3.0)  # fem's mesh
TINY = ["--gaps", "0,0.002", "--currents", "0,10"]
OUTPUTS = ("flux_force_map.csv", "inductance_table.csv", "moment_map.csv")


@pytest.fixture()
def pad_file(tmp_path) -> Path:
    path = tmp_path / "pad.yaml"
    mesh = {k: getattr(IN_LOOP_PAD, k) for k in ("min_size_m", "max_size_m", "growth_rate")}
    path.write_text("pad: " + json.dumps(mesh) + "\n")
    return path


def _table(pad_file: Path, out: Path, cache: Path, monkeypatch, *extra: str) -> int:
    monkeypatch.setenv("MAGBRAKE_CACHE", str(cache))
    return main(["fem", "table", "--config", str(pad_file), "--out", str(out), "--moments",
                 *TINY, *extra])


def _assert_same_maps(a: Path, b: Path) -> None:
    for name in OUTPUTS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    for name, cls in (("flux_force_map.npz", T.FluxForceMap), ("moment_map.npz", T.MomentMap)):
        x, y = cls.load(a / name), cls.load(b / name)
        for field in x.__dataclass_fields__:
            if field != "meta":
                np.testing.assert_array_equal(getattr(x, field), getattr(y, field), err_msg=field)
        assert x.meta == y.meta


def test_two_workers_give_the_maps_of_one_bitwise(tmp_path, pad_file, monkeypatch,
                                                  capsys) -> None:
    assert _table(pad_file, tmp_path / "one", tmp_path / "c1", monkeypatch, "--jobs", "1") == 0
    serial = capsys.readouterr().err
    assert _table(pad_file, tmp_path / "two", tmp_path / "c2", monkeypatch, "--jobs", "2") == 0
    parallel = capsys.readouterr().err
    _assert_same_maps(tmp_path / "one", tmp_path / "two")
    for err in (serial, parallel):  # progress, one line a solve
        assert "fem table: [1/6] " in err and "fem table: [20/20] " in err
    # the moment map's untilted solves are the flux map's: read from the solve cache
    assert "4 of 20 solves from the cache" in parallel
    # a second run reads the finished maps
    assert _table(pad_file, tmp_path / "again", tmp_path / "c2", monkeypatch, "--jobs", "2") == 0
    assert "using cached" in capsys.readouterr().err
    _assert_same_maps(tmp_path / "one", tmp_path / "again")


def test_an_interrupted_run_resumes_from_its_cache(tmp_path) -> None:
    """Each finished solve is cached at once; a run stopped after three solves and restarted
    solves the rest only, to the results of an uninterrupted run; a truncated point file (not
    one this code writes: it renames complete files into place) is solved again."""
    pad = IN_LOOP_PAD
    points = [T.SolvePoint(0.001, i) for i in (0.0, 5.0, 10.0)] + \
        [T.SolvePoint(0.001, 10.0, "pitch", 2e-4), T.SolvePoint(0.001, 10.0, "roll", 2e-4)]
    reference = T.run_solves(pad, points, progress=None)
    cache = tmp_path / "cache"
    lines: list[str] = []

    def stop_after_three(msg: str) -> None:
        lines.append(msg)
        if len(lines) == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        T.run_solves(pad, points, cache_dir=cache, progress=stop_after_three)
    files = sorted(cache.glob("solves_*/*.json"))
    assert len(files) == 3 and not list(cache.glob("solves_*/.*"))
    files[1].write_text(files[1].read_text()[:20])  # truncated
    lines.clear()
    resumed = T.run_solves(pad, points, cache_dir=cache, progress=lines.append)
    assert resumed == reference
    assert lines[0].startswith("fem table: 2 of 5 solves from the cache")
    assert len(lines) == 1 + 3  # the summary, then the three solves left


def test_a_solve_interrupted_while_written_leaves_no_file(tmp_path, monkeypatch) -> None:
    pad = IN_LOOP_PAD

    def killed(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(T.os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        T.run_solves(pad, [T.SolvePoint(0.001, 0.0)], cache_dir=tmp_path, progress=None)
    assert [p for p in tmp_path.rglob("*") if p.is_file()] == []


def test_a_dask_cluster_gives_the_same_maps(tmp_path, pad_file, monkeypatch, capsys) -> None:
    distributed = pytest.importorskip("distributed")
    assert _table(pad_file, tmp_path / "one", tmp_path / "c1", monkeypatch) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert _table(pad_file, tmp_path / "dask", tmp_path / "c2", monkeypatch,
                      "--scheduler", cluster.scheduler_address) == 0
    assert "fem table: [20/20] " in capsys.readouterr().err
    _assert_same_maps(tmp_path / "one", tmp_path / "dask")


def test_bad_engine_options_are_refused(tmp_path, pad_file, monkeypatch, capsys) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr(T, "_SCHEDULER_TIMEOUT_S", 1)
    for extra, message in ((["--jobs", "0"], "--jobs: expected at least 1, found 0"),
                           (["--gaps", "0,x"], "--gaps: expected comma-separated numbers"),
                           (["--currents", "1,2"], "--currents: expected the first current 0"),
                           (["--scheduler", "tcp://127.0.0.1:9"],
                            "--scheduler tcp://127.0.0.1:9: cannot connect")):
        assert _table(pad_file, tmp_path / "t", tmp_path / "c", monkeypatch, *extra) == 1, extra
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err
    assert not os.path.exists(tmp_path / "t" / "moment_map.csv")
