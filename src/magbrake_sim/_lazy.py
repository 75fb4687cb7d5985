"""Lazy public names of a package: its ``__init__`` says which submodule defines each name,
and the submodule is imported on first access, so importing the package (or one light
submodule such as ``magbrake_sim.errors``) loads neither numba nor scipy."""
from __future__ import annotations

import importlib
import sys
import types
from typing import Any


class _LazyPackage(types.ModuleType):
    """A package module whose public names are imported on first access (``_exports``: name
    -> submodule). A function named like its submodule (``magbrake_sim.simulate``) stays the
    package attribute when the submodule is imported (the import system binds the package
    attribute to the module), as after an eager ``from .simulate import simulate``."""

    _exports: dict[str, str] = {}

    def __getattr__(self, name: str) -> Any:
        module = self._exports.get(name)
        if module is None:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{module}", self.__name__), name)
        setattr(self, name, value)
        return value

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(value, types.ModuleType) and self._exports.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)

    def __dir__(self) -> list[str]:
        return sorted(set(vars(self)) | set(self._exports))


def lazy_package(package: str, exports: dict[str, str]) -> None:
    """Make the (already imported) module ``package`` resolve ``exports`` (public name ->
    submodule, relative) on first access."""
    module = sys.modules[package]
    module.__class__ = type("LazyPackage", (_LazyPackage,), {"_exports": dict(exports)})
