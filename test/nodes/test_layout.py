"""The colcon / ``ros2 run`` layout: colcon-common-extensions (from PyPI) builds the workspace
against the venv's ros-* wheels; ``ros2 run magbrake_sim <exe>`` needs
``<prefix>/lib/magbrake_sim/<exe>`` and the ament resource index entries of both packages.

The repository root is itself a package (magbrake_sim, ament_python), and colcon does not
descend into a package, so src/magbrake_msgs is only found when named as a second base path:
``colcon build --base-paths . src/magbrake_msgs`` (src/magbrake_msgs/vendor has COLCON_IGNORE).
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD_TIMEOUT_S = 900  # [s] the interface package takes 1-2 min on 2 cores
pytestmark = pytest.mark.slow


def _executables() -> list[str]:
    text = (REPO / "setup.py").read_text()
    block = text[text.index("CONSOLE_SCRIPTS = ["):text.index("]", text.index("CONSOLE_SCRIPTS"))]
    return re.findall(r'"(\w+) = magbrake_sim\.nodes\.', block)


def _colcon() -> list[str]:
    exe = Path(sys.executable).parent / "colcon"
    if not exe.exists():
        pytest.skip("colcon is not installed (requirements-build.txt)")
    return [str(exe)]


def _env() -> dict[str, str]:
    prefix = sys.prefix
    env = dict(os.environ, AMENT_PREFIX_PATH=prefix, CMAKE_PREFIX_PATH=prefix,
               PATH=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    env.pop("COLCON_PREFIX_PATH", None)
    return env


def test_colcon_finds_both_packages_with_two_base_paths():
    out = subprocess.run([*_colcon(), "list", "--base-paths", str(REPO),
                          str(REPO / "src" / "magbrake_msgs")], capture_output=True, text=True,
                         check=True, env=_env(), cwd=REPO).stdout
    names = sorted(line.split()[0] for line in out.splitlines() if line.strip())
    assert names == ["magbrake_msgs", "magbrake_sim"]


def test_colcon_build_lays_out_executables_and_resource_index(tmp_path):
    cmd = [*_colcon(), "--log-base", str(tmp_path / "log"), "build",
           "--base-paths", str(REPO), str(REPO / "src" / "magbrake_msgs"),
           "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install"),
           "--cmake-args", "-G", "Ninja", "-DBUILD_TESTING=OFF",
           f"-DPython3_EXECUTABLE={sys.executable}"]
    result = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=tmp_path,
                            timeout=BUILD_TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    install = tmp_path / "install"
    executables = _executables()
    assert {"clock", "supply_circuit", "em_solver", "pad_dynamics", "rig_sensors",
            "test_sequence", "current_controller", "rig"} <= set(executables)
    for exe in executables:
        path = install / "magbrake_sim" / "lib" / "magbrake_sim" / exe
        assert path.is_file() and os.access(path, os.X_OK), path
    index = "share/ament_index/resource_index"
    assert (install / "magbrake_sim" / index / "packages" / "magbrake_sim").is_file()
    assert (install / "magbrake_sim" / "share" / "magbrake_sim" / "package.xml").is_file()
    assert (install / "magbrake_sim" / "share" / "magbrake_sim" / "config" /
            "rig.params.yaml").is_file()
    for kind in ("packages", "rosidl_interfaces"):
        assert (install / "magbrake_msgs" / index / kind / "magbrake_msgs").is_file()
    site = install / "magbrake_msgs" / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}"
    assert list(site.glob("site-packages/magbrake_msgs/msg/_circuit_state.py"))
    assert not (install / "tf2_msgs").exists()  # the vendored copy is for pip installs only
    shutil.rmtree(tmp_path / "build", ignore_errors=True)
