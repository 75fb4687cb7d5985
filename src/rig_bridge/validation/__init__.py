"""Validation of the electromagnetic models against a recording: the recording's commands
drive the in-process simulation (``magbrake_sim.simulate``), the simulated instrument readings
are compared with the recorded ones (``magbrake validate``)."""
from __future__ import annotations

from .recording import Recording, load_recording
from .run import validate

__all__ = ["Recording", "load_recording", "validate"]
