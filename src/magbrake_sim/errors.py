"""Errors of magbrake's own, so callers can tell a bad configuration from a failed solve."""

__all__ = ["MagbrakeError", "ConfigError", "ModelError", "SolverError"]


class MagbrakeError(Exception):
    """Base of every error magbrake raises on purpose."""


class ConfigError(MagbrakeError):
    """A configuration file or value is malformed or physically impossible.

    The message names the file, the key path, what was expected and what was found.
    """


class ModelError(MagbrakeError):
    """A model was asked for something outside its domain (unknown name, bad parameter)."""


class SolverError(MagbrakeError):
    """A numerical solve did not converge; results are never returned silently unconverged."""
