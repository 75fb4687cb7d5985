"""Importing the packages is cheap and has no side effects; numba's cache is set up by the
modules that compile kernels (magbrake_sim._lazy, magbrake_sim._numba_cache)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("numba", "scipy", "matplotlib", "pydantic", "yaml", "magbrake_sim._numba_cache")


def _run(code: str) -> dict:
    """Runs ``code`` in a fresh interpreter (no NUMBA_CACHE_DIR) and returns what it printed
    as JSON."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.parametrize("modules", ["magbrake_sim", "magbrake_sim.errors", "magbrake_sim.em",
                                     "magbrake_sim.fem", "magbrake_sim.em.registry"])
def test_import_loads_nothing_heavy_and_leaves_the_environment(modules):
    got = _run(f"import json, os, sys; env = dict(os.environ); import {modules}; "
               f"print(json.dumps({{'heavy': [m for m in {HEAVY!r} if m in sys.modules], "
               f"'environment_unchanged': env == dict(os.environ)}}))")
    assert got == {"heavy": [], "environment_unchanged": True}


def test_public_names_resolve_on_first_use():
    """``from magbrake_sim import simulate`` is the function, also after the submodule of the
    same name was imported; unknown names are an AttributeError."""
    got = _run(
        "import json, magbrake_sim, magbrake_sim.simulate\n"
        "from magbrake_sim import simulate, load_config, Rig\n"
        "from magbrake_sim.em import MODEL_NAMES\n"
        "from magbrake_sim.fem import PadGeometry\n"
        "try:\n    magbrake_sim.nope\n    missing = False\nexcept AttributeError:\n"
        "    missing = True\n"
        "print(json.dumps({'simulate': callable(simulate) and simulate.__name__,"
        " 'load_config': load_config.__module__, 'Rig': Rig.__module__,"
        " 'models': list(MODEL_NAMES), 'pad': PadGeometry.__module__, 'missing': missing,"
        " 'listed': {'simulate', 'load_config'} <= set(dir(magbrake_sim))}))")
    assert got == {"simulate": "simulate", "load_config": "magbrake_sim.config",
                   "Rig": "magbrake_sim.rig", "pad": "magbrake_sim.fem.pad", "missing": True,
                   "models": ["literature", "lumped", "table", "magnetic_circuit", "flux_map",
                              "fem"],
                   "listed": True}


def test_numba_cache_is_set_up_by_the_kernel_modules_and_reused():
    """The first kernel module imported points numba at the digest-named cache (also in the
    environment, for child processes); a second process loads the kernel from that cache."""
    code = ("import json, os, numpy as np\n"
            "from magbrake_sim import _numba_cache\n"
            "from magbrake_sim.tables import search_right\n"
            "import numba\n"
            "search_right(np.array([0.0, 1.0]), 0.5)\n"
            "print(json.dumps({'dir': _numba_cache.CACHE_DIR,"
            " 'env': os.environ['NUMBA_CACHE_DIR'], 'numba': numba.config.CACHE_DIR,"
            " 'hits': sum(search_right.stats.cache_hits.values())}))")
    first = _run(code)
    assert first["dir"] == first["env"] == first["numba"]
    assert Path(first["dir"]).name.startswith("numba-")
    assert list(Path(first["dir"]).rglob("*search_right*.nbi"))
    second = _run(code)
    assert second["dir"] == first["dir"] and second["hits"] >= 1


def test_processes_started_together_share_one_cache():
    """Node processes started at once each set the cache up: all pick the same directory."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = "from magbrake_sim import _numba_cache; print(_numba_cache.CACHE_DIR)"
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              text=True) for _ in range(8)]
    dirs = {proc.communicate(timeout=300)[0].strip() for proc in procs}
    assert all(proc.returncode == 0 for proc in procs)
    assert len(dirs) == 1 and Path(dirs.pop()).name.startswith("numba-")
