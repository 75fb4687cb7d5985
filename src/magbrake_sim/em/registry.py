"""Model names -> constructors, built from a rig configuration (per-pad values as arrays).

The registry is the one list of model names: :func:`model_names` (and its live view
``MODEL_NAMES``) include every model :func:`register_model` added. Each constructor imports
its model's module when it is called, so asking for the names loads no model.
"""
from __future__ import annotations

import importlib
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Callable

import numpy as np

from ..errors import ModelError

if TYPE_CHECKING:
    from ..config import RigConfig
    from .base import ElectromagneticModel

__all__ = ["MODEL_NAMES", "model_names", "create_model", "register_model"]

Factory = Callable[["RigConfig"], "ElectromagneticModel"]


def _pad_array(cfg: RigConfig, key: str) -> np.ndarray:
    return np.array([getattr(p, key) for p in cfg.pad_parameters()], dtype=float)


def _literature(cfg: RigConfig) -> ElectromagneticModel:
    from .analytic import LiteratureModel
    return LiteratureModel(
        cfg.pads.count, turns=_pad_array(cfg, "turns"),
        air_gap_area_m2=_pad_array(cfg, "air_gap_area_m2"),
        path_length_m=_pad_array(cfg, "magnetic_path_length_m"),
        relative_permeability=cfg.electromagnetic.literature.relative_permeability)


def _lumped(cfg: RigConfig) -> ElectromagneticModel:
    from .analytic import LumpedModel
    c = cfg.electromagnetic.lumped
    return LumpedModel(
        cfg.pads.count, turns=_pad_array(cfg, "turns"),
        air_gap_area_m2=_pad_array(cfg, "air_gap_area_m2"),
        path_length_m=_pad_array(cfg, "magnetic_path_length_m"),
        relative_permeability=c.relative_permeability, alpha=c.alpha,
        dispersed_gap_m=c.dispersed_gap_m)


def _table(cfg: RigConfig) -> ElectromagneticModel:
    from .analytic import TableModel
    turns = _pad_array(cfg, "turns")
    # The table is for the default pad's turn count; L scales with N² for other pads.
    reference_turns = cfg.pads.defaults.turns
    return TableModel(cfg.pads.count, file=cfg.data_path(cfg.electromagnetic.table.file),
                      scale=(turns / reference_turns) ** 2)


def _magnetic_circuit(cfg: RigConfig) -> ElectromagneticModel:
    from ..materials import BHCurve
    from .magnetic_circuit import MagneticCircuitModel
    c = cfg.electromagnetic.magnetic_circuit
    return MagneticCircuitModel(
        cfg.pads.count, turns=_pad_array(cfg, "turns"), residual_gap_m=c.residual_gap_m,
        pole_length_m=c.pole_length_m, pole_width_m=c.pole_width_m, pole_offset_m=c.pole_offset_m,
        fringing_factor=c.fringing_factor, core_length_m=c.core_length_m,
        core_area_m2=c.core_area_m2, rail_length_m=c.rail_length_m, rail_area_m2=c.rail_area_m2,
        leakage_permeance_H=c.leakage_permeance_H,
        core_bh=BHCurve.from_csv(cfg.data_path(c.core_bh_file), extension=c.bh_extension,
                                 saturation_polarization_T=c.core_saturation_polarization_T),
        rail_bh=BHCurve.from_csv(cfg.data_path(c.rail_bh_file), extension=c.bh_extension,
                                 saturation_polarization_T=c.rail_saturation_polarization_T))


def _lazy(module: str, attr: str) -> Factory:
    def build(cfg: RigConfig) -> ElectromagneticModel:
        try:
            # Relative to this package: a copy imported under another name (a benchmark's
            # baseline tree) gets its own FEM package, not the installed one.
            factory = getattr(importlib.import_module(module, __package__), attr)
        except (ImportError, AttributeError) as exc:
            raise ModelError(f"model needs {module}.{attr}, which is not available "
                             f"({exc})") from None
        return factory(cfg)
    return build


_FACTORIES: dict[str, Factory] = {
    "literature": _literature,
    "lumped": _lumped,
    "table": _table,
    "magnetic_circuit": _magnetic_circuit,
    # The complete model and its flux map live in magbrake_sim.fem (imported on demand).
    "flux_map": _lazy("..fem.models", "flux_map_from_config"),
    "fem": _lazy("..fem.models", "fem_from_config"),
}


def model_names() -> tuple[str, ...]:
    """The names :func:`create_model` accepts: the built-in models, then the registered ones."""
    return tuple(_FACTORIES)


class _ModelNames(Sequence):
    """``MODEL_NAMES``: a read-only, live view of :func:`model_names` (``in``, iteration,
    ``len``, indexing and ``", ".join`` see the models registered since)."""

    def __getitem__(self, index):
        return model_names()[index]

    def __len__(self) -> int:
        return len(_FACTORIES)

    def __contains__(self, name: object) -> bool:
        return name in _FACTORIES

    def __iter__(self) -> Iterator[str]:
        return iter(model_names())

    def __repr__(self) -> str:
        return repr(model_names())


MODEL_NAMES: Sequence[str] = _ModelNames()


def register_model(name: str, factory: Factory) -> None:
    """Add (or replace) the model ``name``: ``factory(cfg)`` returns an
    :class:`~magbrake_sim.em.base.ElectromagneticModel` for the pads of ``cfg``."""
    if not isinstance(name, str) or not name or not callable(factory):
        raise ModelError(f"register_model: expected a non-empty name and a callable factory, "
                         f"found {name!r} and {factory!r}")
    _FACTORIES[name] = factory


def create_model(name: str, cfg: RigConfig) -> ElectromagneticModel:
    """The electromagnetic model ``name`` for the pads of ``cfg``."""
    try:
        factory = _FACTORIES[name]
    except KeyError:
        raise ModelError(f"unknown electromagnetic model '{name}' (available: "
                         f"{', '.join(_FACTORIES)})") from None
    return factory(cfg)
