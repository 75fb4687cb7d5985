"""The contract every electromagnetic model implements (literature, lumped, table,
magnetic_circuit, and the complete FEM model and its flux map).

A model instance covers all n pads of a rig (per-pad parameters are arrays), so the simulator
evaluates every pad in one vectorised call. Frames and signs (REP-103, right-handed, SI):
the rail frame has x along the rail, y normal to the rail head pointing out of it (up, towards
the pad), z = x × y lateral. A pad's pose is that of its face centre relative to the rail head's
top surface: (x, y, z) [m] and small rotation angles (α about x, β about y, γ about z) [rad], so
``pose[:, 1]`` is the air gap y, positive when open. An attracting force is negative along y.
"""
from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = ["POSE_AXES", "MagneticState", "ElectromagneticModel"]

POSE_AXES = ("x", "y", "z", "alpha", "beta", "gamma")  # the paper's x = (x y z α β γ)


@dataclass
class MagneticState:
    """What a model returns for n pads at currents i [A] and poses x (n, 6).

    ``force_N`` and ``moment_Nm`` act on the pad (about its face centre), in the rail frame.
    For an energy-consistent model ``(force, moment) = ∂W'/∂x`` at constant current, with the
    co-energy ``W' = ∫0^i ψ di``; ``dflux_dpose = ∂ψ/∂x`` at constant current then equals
    ``∂(force, moment)/∂i`` (reciprocity).
    """

    flux_linkage_Wb: np.ndarray  # ψ, (n,)
    incremental_inductance_H: np.ndarray  # ∂ψ/∂i at constant pose, (n,)
    dflux_dpose: np.ndarray  # ∂ψ/∂x at constant current, (n, 6) [Wb/m, Wb/rad]
    force_N: np.ndarray  # (n, 3)
    moment_Nm: np.ndarray  # (n, 3)
    energy_J: np.ndarray  # magnetic energy W = ∫0^ψ i dψ, (n,)
    coenergy_J: np.ndarray  # W' = i ψ - W, (n,)
    stats: dict[str, Any] = field(default_factory=dict)  # solver statistics (iterations, residual)

    @property
    def generalized_force(self) -> np.ndarray:
        """(n, 6): force and moment stacked in the order of the pose."""
        return np.concatenate([self.force_N, self.moment_Nm], axis=1)

    def motional_emf_V(self, pose_rate: np.ndarray) -> np.ndarray:
        """(n,): the motional back-EMF (∂ψ/∂x)·ẋ of each winding [V] for the pads' pose rates
        ``pose_rate`` (n, 6) [m/s, rad/s], at the pose this state was evaluated at."""
        return np.sum(self.dflux_dpose * pose_rate, axis=1)


class ElectromagneticModel(ABC):
    """One electromagnetic model for n pads. Subclasses set ``name`` and implement evaluate."""

    name: ClassVar[str] = "base"
    #: False for a model whose force is not the derivative of its co-energy (literature Eq 19).
    energy_consistent: ClassVar[bool] = True
    #: True when evaluate() changes nothing in the model (no warm start, no statistics), so
    #: that the rigs of one configuration may share one built instance instead of copies.
    stateless: ClassVar[bool] = False

    def __init__(self, pads: int) -> None:
        self.pads = int(pads)

    def copy_for_run(self) -> "ElectromagneticModel":
        """The model for another rig: itself when stateless, else a copy that shares nothing
        a run changes (here: a deep copy)."""
        return self if self.stateless else copy.deepcopy(self)

    @abstractmethod
    def evaluate(self, current_A: np.ndarray, pose: np.ndarray) -> MagneticState:
        """Flux linkage, its derivatives, force, moment and energies for every pad."""

    def describe(self) -> dict[str, Any]:
        """Parameters worth reporting in a summary (JSON-serialisable)."""
        return {"model": self.name}

    @staticmethod
    def _as_inputs(current_A, pose, pads: int) -> tuple[np.ndarray, np.ndarray]:
        i = np.asarray(current_A, dtype=float).reshape(pads)
        x = np.asarray(pose, dtype=float).reshape(pads, 6)
        return i, x
