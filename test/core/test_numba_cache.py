"""numba's cache directory follows the kernel modules' sources (magbrake_sim._numba_cache)."""
from pathlib import Path

from magbrake_sim import _numba_cache


def test_kernel_digest_changes_with_any_kernel_module_and_only_with_those(tmp_path: Path):
    """An edit of a module that a cached kernel inlines from must change the cache directory
    (numba alone would keep the caller's stale code); an edit elsewhere must not."""
    package = tmp_path / "pkg"
    (package / "em").mkdir(parents=True)
    (package / "kernels.py").write_text("import numba\n@numba.njit(cache=True)\ndef f(x):\n"
                                        "    return x\n")
    (package / "em" / "kernel.py").write_text("import numba\nK = 1.0\n")
    (package / "config.py").write_text("NAME = 'a'\n")
    before = _numba_cache.kernel_sources_digest(package)
    (package / "config.py").write_text("NAME = 'b'\n")
    assert _numba_cache.kernel_sources_digest(package) == before
    # Mentioning numba (a comment, a docstring) does not make a module a kernel module.
    (package / "config.py").write_text("# numba's threads are limited elsewhere\nNAME = 'c'\n")
    assert _numba_cache.kernel_sources_digest(package) == before
    (package / "em" / "kernel.py").write_text("import numba\nK = 2.0\n")
    assert _numba_cache.kernel_sources_digest(package) != before



def test_stale_caches_are_pruned_but_not_the_recent_ones(tmp_path: Path):
    """Each kernel edit starts a cache directory; the old ones go, except the two most recently
    used (numba-fresh and numba-a here) and any used in the last ten minutes."""
    import os
    import time
    current = tmp_path / "numba-current"
    current.mkdir()
    now = time.time()
    ages_h = {"numba-a": 1, "numba-b": 2, "numba-c": 3, "numba-d": 4}
    for name, hours in ages_h.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "f.nbi").write_text("x")
        os.utime(tmp_path / name, (now - 3600 * hours, now - 3600 * hours))
    (tmp_path / "numba-fresh").mkdir()  # used a minute ago: kept although not in the two newest
    os.utime(tmp_path / "numba-fresh", (now - 60, now - 60))
    (tmp_path / "other").mkdir()
    removed = _numba_cache.prune_stale(current)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["numba-a", "numba-current", "numba-fresh", "other"]
    assert sorted(p.name for p in removed) == ["numba-b", "numba-c", "numba-d"]
