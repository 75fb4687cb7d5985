"""The detachment test of the paper's Section 4, as the rig's controller runs it.

Phases: ``contact`` (winding energised, no pull, until the ammeter current is steady) →
``pull`` (force-controlled ramp on every pad's actuator; each pad, once detached, goes to
``after_detachment``: ``lift`` = its actuator switches to position control and lifts the pad
to ``lift_gap_m`` along a bumpless critically damped reference; ``release`` = its force is set to
zero, as the paper says) → ``hold`` (until
``lift_time_s`` after the last detachment) → ``lower`` (position target back to the rail) →
``dwell`` (no pull) → the next ``pull``, ``detachments`` times; then ``done``
(``detachments: 0``: ``done`` as the contact phase ends, no pull).

A pad counts as detached when its gap exceeds ``detachment_gap_m``; the detachment is
recorded at the instant its contact force vanished, with the actuator (load-cell) force of
that instant. Each pad's actuator is in one of three modes, constant between transitions, so
the actuator force is a smooth function of time and state inside a segment (the stiff
integrator restarts at every transition).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import RigConfig

__all__ = ["TestSequence", "Observation", "Detachment", "MODE_FREE", "MODE_FORCE", "MODE_SERVO"]

from .kernels import MODE_FORCE, MODE_FREE, MODE_SERVO, actuator_law


@dataclass
class Observation:
    """What the sequence controller sees of the rig at time t."""

    t_s: float
    gap_m: np.ndarray  # (n,) face-centre gap
    gap_rate_m_s: np.ndarray  # (n,)
    in_contact: np.ndarray  # (n,) bool
    supply_current_A: float
    supply_current_rate_A_s: float


@dataclass
class Detachment:
    pad: int  # 1-based
    cycle: int  # 1-based
    t_s: float  # instant the contact force vanished
    load_cell_N: float  # actuator force at that instant
    t_detected_s: float  # instant the gap passed detachment_gap_m


@dataclass
class TestSequence:
    cfg: RigConfig
    pads: int
    phase: str = "contact"
    phase_start_s: float = 0.0
    cycle: int = 0  # detachments completed on every pad
    # per-pad state (one entry per pad), set in __post_init__
    mode: np.ndarray = field(init=False)
    force_start_N: np.ndarray = field(init=False)
    force_rate_N_s: np.ndarray = field(init=False)
    mode_start_s: np.ndarray = field(init=False)
    target_goal_m: np.ndarray = field(init=False)
    target_a_m: np.ndarray = field(init=False)
    target_b_m_s: np.ndarray = field(init=False)
    detached: np.ndarray = field(init=False)
    last_contact_s: np.ndarray = field(init=False)
    detachments: list[Detachment] = field(default_factory=list)
    phase_log: list[tuple[float, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        n = self.pads
        self.s = self.cfg.sequence
        self.mode = np.full(n, MODE_FREE)
        self.force_start_N = np.zeros(n)
        self.force_rate_N_s = np.zeros(n)
        self.mode_start_s = np.zeros(n)
        self.target_goal_m = np.zeros(n)
        self.target_a_m = np.zeros(n)
        self.target_b_m_s = np.zeros(n)
        self.detached = np.zeros(n, dtype=bool)
        self.last_contact_s = np.zeros(n)
        if not self.s.enabled:
            self.phase = "done"
        self.phase_log.append((0.0, self.phase))

    @property
    def finished(self) -> bool:
        return self.phase == "done"

    # -- actuator law --------------------------------------------------------------------
    def _start_servo(self, pads: np.ndarray, t_s: float, gap_m, gap_rate_m_s,
                     goal_m: float) -> None:
        self.mode[pads] = MODE_SERVO
        self.mode_start_s[pads] = t_s
        self.target_goal_m[pads] = goal_m
        self.target_a_m[pads] = gap_m[pads] - goal_m
        self.target_b_m_s[pads] = gap_rate_m_s[pads] + self.s.servo_bandwidth_rad_s * (
            gap_m[pads] - goal_m)

    def actuator_columns(self) -> np.ndarray:
        """The per-pad actuator modes packed for :func:`kernels.actuator_law` (n, 7)."""
        columns = np.empty((self.pads, 7))
        columns.T[:] = (self.mode, self.force_start_N, self.force_rate_N_s, self.mode_start_s,
                        self.target_goal_m, self.target_a_m, self.target_b_m_s)
        return columns

    def actuator_force(self, t_s: float, gap_m: np.ndarray, gap_rate_m_s: np.ndarray) -> np.ndarray:
        """Actuator force along +y [N] on each pad (what each load cell reads)."""
        out = np.empty(self.pads)
        actuator_law(float(t_s), np.ascontiguousarray(gap_m, dtype=float),
                     np.ascontiguousarray(gap_rate_m_s, dtype=float), self.actuator_columns(),
                     self.s.servo_bandwidth_rad_s, self.s.lift_stiffness_N_per_m,
                     self.s.lift_damping_N_s_per_m, out)
        return out

    # -- transitions ---------------------------------------------------------------------
    def next_scheduled_time(self) -> float:
        """The next time at which a time-based transition is due (inf if none)."""
        s = self.s
        if self.phase == "contact":
            return self.phase_start_s + s.contact_max_s
        if self.phase == "hold":
            return self.phase_start_s + s.lift_time_s
        if self.phase == "dwell":
            return self.phase_start_s + s.dwell_s
        return np.inf

    def _enter(self, phase: str, t_s: float) -> None:
        self.phase = phase
        self.phase_start_s = t_s
        self.phase_log.append((t_s, phase))

    def _start_pull(self, t_s: float) -> None:
        self._enter("pull", t_s)
        self.mode[:] = MODE_FORCE
        self.force_start_N[:] = self.s.pull_start_N
        self.force_rate_N_s[:] = self.s.pull_rate_N_per_s
        self.mode_start_s[:] = t_s
        self.detached[:] = False

    def probe(self, obs: Observation) -> bool:
        """Whether :meth:`update` would change anything at ``obs`` (an actuator mode or the
        phase), without changing self (the integrators bisect on it to locate a transition).
        The same predicates as :meth:`update`'s, evaluated without a trial copy."""
        s = self.s
        if self.phase == "contact":
            return self._contact_done(obs)
        if self.phase == "pull":
            return bool(self._newly_detached(obs).any() or self.detached.all())
        if self.phase == "hold":
            return self._elapsed(obs.t_s, s.lift_time_s)
        if self.phase == "lower":
            # update frees the landed servos first, so with every pad in contact none is left
            return bool(self._landed(obs).any() or np.all(obs.in_contact))
        if self.phase == "dwell":
            return self._elapsed(obs.t_s, s.dwell_s)
        return False

    def _elapsed(self, t_s: float, duration_s: float) -> bool:
        """The current phase has lasted ``duration_s``."""
        return t_s >= self.phase_start_s + duration_s - 1e-12

    def _contact_done(self, obs: Observation) -> bool:
        """Contact phase over: steady current after the minimum time, or the maximum time."""
        s = self.s
        return (obs.t_s - self.phase_start_s >= s.contact_min_s and self._steady(obs)) or \
            self._elapsed(obs.t_s, s.contact_max_s)

    def _newly_detached(self, obs: Observation) -> np.ndarray:
        """Pads still pulled whose gap passed the detachment threshold."""
        return (self.mode == MODE_FORCE) & (obs.gap_m > self.s.detachment_gap_m)

    def _landed(self, obs: Observation) -> np.ndarray:
        """Pads lowered by the servo that are back in contact."""
        return (self.mode == MODE_SERVO) & obs.in_contact

    def _steady(self, obs: Observation) -> bool:
        """The ammeter current's rate within the steady-current tolerance."""
        return (abs(obs.supply_current_rate_A_s)
                <= self.s.steady_current_tolerance_per_s * max(abs(obs.supply_current_A), 1e-9))

    def update(self, obs: Observation) -> bool:
        """Apply every transition due at ``obs``; True when an actuator mode changed."""
        s = self.s
        t = obs.t_s
        changed = False
        self.last_contact_s = np.where(obs.in_contact, t, self.last_contact_s)
        if self.phase == "contact":
            if self._contact_done(obs):
                if s.detachments == 0:
                    self._enter("done", t)  # the contact phase only (steady current)
                else:
                    self._start_pull(t)
                    changed = True
        elif self.phase == "pull":
            newly = self._newly_detached(obs).nonzero()[0]
            if newly.size:
                t_lost = self.last_contact_s[newly]
                load = self.force_start_N[newly] + self.force_rate_N_s[newly] * (
                    t_lost - self.mode_start_s[newly])
                self.detachments += [Detachment(int(k) + 1, self.cycle + 1, float(tk),
                                                float(fk), t)
                                     for k, tk, fk in zip(newly, t_lost, load, strict=True)]
                self.detached[newly] = True
                self.mode_start_s[newly] = t
                self.force_rate_N_s[newly] = 0.0
                self.force_start_N[newly] = 0.0
                if s.after_detachment == "lift":
                    self._start_servo(newly, t, obs.gap_m, obs.gap_rate_m_s, s.lift_gap_m)
                else:
                    self.mode[newly] = MODE_FREE
                changed = True
            if self.detached.all():
                self.cycle += 1
                self._enter("hold", t)
        elif self.phase == "hold":
            if self._elapsed(t, s.lift_time_s):
                self._enter("lower", t)
                lifted = (self.mode == MODE_SERVO).nonzero()[0]
                self._start_servo(lifted, t, obs.gap_m, obs.gap_rate_m_s, 0.0)
                changed = bool(lifted.size)
        elif self.phase == "lower":
            landed = self._landed(obs)
            if landed.any():
                self.mode[landed] = MODE_FREE
                changed = True
            if not (self.mode == MODE_SERVO).any() and np.all(obs.in_contact):
                self._enter("dwell", t)
        elif self.phase == "dwell":
            if self._elapsed(t, s.dwell_s):
                if self.cycle >= s.detachments:
                    self._enter("done", t)
                else:
                    self._start_pull(t)
                    changed = True
        return changed
