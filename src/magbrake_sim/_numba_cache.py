"""numba's on-disk cache, keyed by the sources of every module that holds compiled kernels.

numba invalidates a cached function when *its own* source file changes, not when a kernel it
calls (and inlines) from another module does: after an edit of kernels.py or
em/flux_map_kernel.py alone, the compiled integrator's cached kernels would keep running the
old mechanics or the old flux-map evaluation. Caching into a directory named by a digest of all
kernel modules' sources makes any such edit start a fresh cache. A user's own
``NUMBA_CACHE_DIR`` is left alone.

Imported by every module that compiles kernels, before its first decorator (numba reads the
cache directory when a function is decorated); importing the package does not import it. The
directory is also put in the environment, so processes started from one that compiled share
it.
"""
from __future__ import annotations

import hashlib
import os
import re
import shutil
import time
from pathlib import Path

import numba

_PACKAGE = Path(__file__).resolve().parent
# A module that holds kernels imports numba; one that only mentions the word (a comment in the
# nodes) must not make its edits recompile every kernel.
_IMPORTS_NUMBA = re.compile(rb"^[ \t]*(?:import|from)[ \t]+numba\b", re.MULTILINE)


def kernel_sources_digest(package: Path = _PACKAGE) -> str:
    """Digest of the package's modules that import numba (path and contents)."""
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        text = path.read_bytes()
        if _IMPORTS_NUMBA.search(text):
            digest.update(path.relative_to(package).as_posix().encode())
            digest.update(text)
    return digest.hexdigest()[:16]


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        # one probe per process: node processes started together set up the cache at once
        probe = path / f".write-test-{os.getpid()}"
        probe.touch()
        probe.unlink()
        return True
    except OSError:
        return False


_KEEP_STALE = 2  # caches of earlier sources kept besides the current one (switching back)
_STALE_AGE_S = 600.0  # and none younger than this (a process of that version may still run)


def prune_stale(current: Path, keep: int = _KEEP_STALE,
                min_age_s: float = _STALE_AGE_S) -> list[Path]:
    """Remove the caches of earlier kernel sources beside ``current`` (each edit of a kernel
    module starts a new one): all but the ``keep`` most recently used, and only those
    unused for ``min_age_s``. Returns what was removed."""
    others = [p for p in current.parent.glob("numba-*") if p.is_dir() and p != current]
    others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    removed = []
    now = time.time()
    for path in others[keep:]:
        if now - path.stat().st_mtime >= min_age_s:
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
    return removed


def configure() -> str:
    """Point numba's cache at a directory for the current kernel sources; returns it."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    name = f"numba-{kernel_sources_digest()}"
    target = _PACKAGE / "__pycache__" / name  # beside the sources, as numba's default
    if not _writable_dir(target):
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        target = root / "magbrake" / name
        target.mkdir(parents=True, exist_ok=True)
    target.touch()  # its mtime says when it was last used (prune_stale)
    prune_stale(target)
    # The environment too: numba's compiler reloads its configuration from it.
    os.environ["NUMBA_CACHE_DIR"] = str(target)
    numba.config.CACHE_DIR = str(target)
    return str(target)


CACHE_DIR = configure()
