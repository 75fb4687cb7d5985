"""The run-control services of a node that ticks (the graph's clock, ``realtime_rig``): start,
pause, resume and step, with one set of rules and answers for both layouts.

A host node mixes :class:`RunControl` in and provides ``run_state`` (a ``ClockStatus.STATE_*``),
``tick`` (the newest tick), ``step_target`` (tick to pause at, or None), and three transitions:
``_start_run()`` (from idle: start ticking; False if not idle), ``_resume(why)`` (from paused:
tick again) and ``_set_state(state, why)`` (log and publish a run-state change).
"""
from __future__ import annotations

from typing import Any

from std_srvs.srv import Trigger

from magbrake_msgs.msg import ClockStatus
from magbrake_msgs.srv import Step

from .topics import SRV_PAUSE, SRV_RESUME, SRV_START, SRV_STEP

__all__ = ["RunControl"]


class RunControl:
    """start / pause / resume / step services over the host's run state (module docstring)."""

    run_state: int
    tick: int
    step_target: int | None

    def _start_run(self) -> bool:
        raise NotImplementedError

    def _resume(self, why: str) -> None:
        raise NotImplementedError

    def _set_state(self, state: int, why: str) -> None:
        raise NotImplementedError

    def create_run_control_services(self) -> None:
        node: Any = self
        node.create_service(Trigger, SRV_START[0], self._srv_start)
        node.create_service(Trigger, SRV_PAUSE[0], self._srv_pause)
        node.create_service(Trigger, SRV_RESUME[0], self._srv_resume)
        node.create_service(Step, SRV_STEP[0], self._srv_step)

    def _srv_start(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        response.success = self._start_run()
        response.message = "started" if response.success else "already started"
        return response

    def _srv_pause(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        response.success = self.run_state == ClockStatus.STATE_RUNNING
        if response.success:
            self._set_state(ClockStatus.STATE_PAUSED, f"pause requested at tick {self.tick}")
        response.message = f"paused at tick {self.tick}" if response.success else "not running"
        return response

    def _srv_resume(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        response.success = self.run_state == ClockStatus.STATE_PAUSED
        if response.success:
            self.step_target = None
            self._resume("resume requested")
        response.message = "resumed" if response.success else "not paused"
        return response

    def _srv_step(self, request: Step.Request, response: Step.Response) -> Any:
        """Run ``request.ticks`` ticks from idle (the first is tick 0's successor: start) or
        from paused, then pause."""
        if request.ticks < 1 or self.run_state not in (ClockStatus.STATE_IDLE,
                                                       ClockStatus.STATE_PAUSED):
            response.success = False
            response.message = "step needs ticks >= 1 and an idle or paused run"
            return response
        self.step_target = self.tick + int(request.ticks)
        response.tick = self.step_target
        if self.run_state == ClockStatus.STATE_IDLE:
            self._start_run()
        else:
            self._resume(f"stepping {request.ticks} tick(s), to tick {self.step_target}")
        response.success, response.message = True, f"running {request.ticks} tick(s)"
        return response
