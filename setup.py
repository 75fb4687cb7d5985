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
    # The rig graph (issue 3): one executable per node, and the launcher.
    "clock = magbrake_sim.nodes.clock:main",
    "supply_circuit = magbrake_sim.nodes.supply_circuit:main",
    "em_solver = magbrake_sim.nodes.em_solver:main",
    "pad_dynamics = magbrake_sim.nodes.pad_dynamics:main",
    "rig_sensors = magbrake_sim.nodes.rig_sensors:main",
    "test_sequence = magbrake_sim.nodes.test_sequence:main",
    "current_controller = magbrake_sim.nodes.controller:main",
    "realtime_rig = magbrake_sim.nodes.realtime_rig:main",
    "rig = magbrake_sim.nodes.rig:main",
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
        (f"share/{PACKAGE}/config",
         glob("config/*.yaml") + glob("config/*.csv") + glob("config/*.json")),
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
