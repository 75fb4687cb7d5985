"""magbrake_sim: emulator of railway magnetic track brake test rigs.

The physics core (this package's top-level modules and ``em``) imports no ROS: configure a rig,
simulate it in process, and get its time series and summary. ``magbrake_sim.nodes`` wraps the
same sub-models in ROS 2 nodes.
"""
from . import _numba_cache  # noqa: F401  (first: numba's cache directory, see the module)
from .config import RigConfig, load_config
from .errors import ConfigError, MagbrakeError, ModelError, SolverError
from .rig import Rig, RigState
from .simulate import SimulationResult, simulate

__all__ = ["RigConfig", "load_config", "Rig", "RigState", "simulate", "SimulationResult",
           "MagbrakeError", "ConfigError", "ModelError", "SolverError"]
__version__ = "0.1.0"
