"""Electromagnetic models behind one interface (:class:`ElectromagneticModel`)."""
from .base import POSE_AXES, ElectromagneticModel, MagneticState

__all__ = ["POSE_AXES", "ElectromagneticModel", "MagneticState"]
