"""An older source tree imported beside the current one, so that a benchmark measures both
side by side in one process (``--baseline-src DIR`` of bench_core.py and bench_fem.py).

DIR holds ``src/magbrake_sim`` (and, optionally, ``config``), e.g. from
``git archive REV src/magbrake_sim config | tar -x -C DIR``.
"""
from __future__ import annotations

import importlib
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType

PACKAGE = "magbrake_baseline"


def import_baseline(src_dir: str | Path) -> ModuleType:
    """DIR/src/magbrake_sim imported as the package ``magbrake_baseline`` (its modules import
    each other relatively). Its default configuration is found beside its src/: DIR/config if
    the tree has one, else this repository's."""
    src_dir = Path(src_dir)
    root = Path(tempfile.mkdtemp(prefix=f"{PACKAGE}_"))
    shutil.copytree(src_dir / "src" / "magbrake_sim", root / "src" / PACKAGE)
    config = src_dir / "config"
    shutil.copytree(config if config.is_dir() else Path(__file__).parents[1] / "config",
                    root / "config")
    sys.path.insert(0, str(root / "src"))
    return importlib.import_module(PACKAGE)
