"""Electromagnetic models behind one interface (:class:`ElectromagneticModel`)."""
from .analytic import LiteratureModel, LumpedModel, TableModel
from .base import POSE_AXES, ElectromagneticModel, MagneticState
from .magnetic_circuit import MagneticCircuitModel
from .registry import MODEL_NAMES, create_model, register_model

__all__ = ["POSE_AXES", "ElectromagneticModel", "MagneticState", "LiteratureModel",
           "LumpedModel", "TableModel", "MagneticCircuitModel", "MODEL_NAMES", "create_model",
           "register_model"]
