"""Electromagnetic models behind one interface (:class:`ElectromagneticModel`); the public
names are imported on first use (``model_names()`` and ``create_model`` load a model's module
only when that model is built)."""
from typing import TYPE_CHECKING

from .._lazy import lazy_package

__all__ = ["POSE_AXES", "ElectromagneticModel", "MagneticState", "LiteratureModel",
           "LumpedModel", "TableModel", "MagneticCircuitModel", "MODEL_NAMES", "model_names",
           "create_model", "register_model"]

lazy_package(__name__, {
    **dict.fromkeys(["LiteratureModel", "LumpedModel", "TableModel"], "analytic"),
    **dict.fromkeys(["POSE_AXES", "ElectromagneticModel", "MagneticState"], "base"),
    "MagneticCircuitModel": "magnetic_circuit",
    **dict.fromkeys(["MODEL_NAMES", "model_names", "create_model", "register_model"],
                    "registry"),
})

if TYPE_CHECKING:
    from .analytic import LiteratureModel, LumpedModel, TableModel
    from .base import POSE_AXES, ElectromagneticModel, MagneticState
    from .magnetic_circuit import MagneticCircuitModel
    from .registry import MODEL_NAMES, create_model, model_names, register_model
