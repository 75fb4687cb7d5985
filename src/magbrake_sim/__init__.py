"""magbrake_sim: emulator of railway magnetic track brake test rigs.

The physics core (this package's top-level modules and ``em``) imports no ROS: configure a rig,
simulate it in process, and get its time series and summary. ``magbrake_sim.nodes`` wraps the
same sub-models in ROS 2 nodes.

Importing the package is cheap and has no side effects: ``load_config``, ``simulate``, ``Rig``
and the other public names are imported on first use (numba's cache is set up by the modules
that compile kernels, see ``_numba_cache``).
"""
from typing import TYPE_CHECKING

from ._lazy import lazy_package
from .errors import ConfigError, MagbrakeError, ModelError, SolverError

__all__ = ["RigConfig", "load_config", "Rig", "RigState", "simulate", "SimulationResult",
           "MagbrakeError", "ConfigError", "ModelError", "SolverError"]
__version__ = "0.1.0"

lazy_package(__name__, {"RigConfig": "config", "load_config": "config", "Rig": "rig",
                        "RigState": "rig", "simulate": "simulate",
                        "SimulationResult": "simulate"})

if TYPE_CHECKING:
    from .config import RigConfig, load_config
    from .rig import Rig, RigState
    from .simulate import SimulationResult, simulate
