"""magbrake_sim: ament_python package (root of the repository).

Installs the Python packages ``magbrake_sim`` (physics core, nodes, CLI) and ``rig_bridge``
(bags). A colcon build lays the executables out as ``lib/magbrake_sim/<executable>`` (see
setup.cfg) so that ``ros2 run magbrake_sim <executable>`` finds them.
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "magbrake_sim"

# Node executables (issue 3) are added here as they land; ``magbrake`` is the CLI.
CONSOLE_SCRIPTS = [
    "magbrake = magbrake_sim.cli:main",
    "magbrake_recorder = rig_bridge.recorder:main",
    "magbrake_player = rig_bridge.player:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    package_dir={"": "src"},
    packages=find_packages("src", exclude=["magbrake_msgs*"]),
    package_data={"magbrake_sim": ["py.typed", "data/*"], "rig_bridge": ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.csv") + glob("config/*.json")),
    ],
    install_requires=["numpy", "scipy", "pyyaml", "pydantic", "matplotlib", "numba"],
    zip_safe=False,
    maintainer="magbrake developers",
    maintainer_email="magbrake@example.org",
    description="ROS 2 emulator of railway magnetic track brake test rigs",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
    python_requires=">=3.10",
)
