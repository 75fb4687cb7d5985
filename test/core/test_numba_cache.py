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

