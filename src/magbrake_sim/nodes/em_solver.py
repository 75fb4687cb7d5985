"""``em_solver``: the electromagnetic model of all pads (any model of the core's registry,
chosen by the ``model`` parameter; the complete FEM one as soon as magbrake_sim.fem provides it).

One evaluation per tick, as ``Rig.step`` does: at the currents and the pose of tick n
(/magbrake/em/state), which both the circuit (incremental inductance, and the motional back-EMF
(∂ψ/∂x)·ẋ at the pads' twist of tick n) and the pad dynamics (force, moment) use for tick n+1.
The EM solver forms the back-EMF because it holds both factors: the circuit then needs no pad
state, one message fewer per tick.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from magbrake_msgs.msg import CircuitState, MagneticState, PadState, SolverStats

from ..em import MODEL_NAMES, create_model
from ..em import MagneticState as CoreMagneticState
from .common import (
    DiagnosticsReporter,
    MessageRing,
    ParamSpec,
    Participant,
    SinceLast,
    declare,
    farray,
    load_rig_config,
    nparray,
    set_stamp,
    spin_node,
)
from .qos import qos_of
from .topics import CIRCUIT_STATE, MAGNETIC_STATE, PAD_STATE, RAIL_FRAME

__all__ = ["EmSolverNode", "main", "to_msg"]

PARAMS = [
    ParamSpec("config_file", "", "rig configuration YAML ('' = default)", read_only=True),
    ParamSpec("model", "", "electromagnetic model (" + ", ".join(MODEL_NAMES) + "); '' takes "
              "electromagnetic.model of the rig configuration", read_only=True),
]


_KNOWN_STATS = frozenset({"iterations", "residual", "converged"})


def to_msg(state: CoreMagneticState, model: str, tick: int, t_ns: int, current_A: np.ndarray,
           pose_rate: np.ndarray, compute_time_s: float,
           msg: MagneticState | None = None) -> MagneticState:
    """magbrake_msgs/MagneticState from the core's MagneticState, with the motional back-EMF at
    the pose rates ``pose_rate`` (n, 6): a new message, or ``msg`` (one of a
    :class:`MessageRing`) with every field set again."""
    stats = state.stats or {}
    extra = {k: float(v) for k, v in stats.items()
             if k not in _KNOWN_STATS and isinstance(v, (int, float, np.floating, np.integer))}
    msg = MagneticState() if msg is None else msg
    msg.tick, msg.model = tick, model
    msg.current_a, msg.force_n = farray(current_A), farray(state.force_N)
    msg.moment_nm, msg.flux_linkage_wb = farray(state.moment_Nm), farray(state.flux_linkage_Wb)
    msg.incremental_inductance_h = farray(state.incremental_inductance_H)
    msg.dflux_dpose = farray(state.dflux_dpose)
    msg.motional_emf_v = farray(state.motional_emf_V(pose_rate))
    msg.energy_j, msg.coenergy_j = farray(state.energy_J), farray(state.coenergy_J)
    solver: SolverStats = msg.solver
    solver.iterations = int(stats.get("iterations", 0))
    solver.residual = float(stats.get("residual", 0.0))
    solver.converged = bool(stats.get("converged", True))
    solver.compute_time_s = compute_time_s
    solver.keys, solver.values = list(extra), farray(list(extra.values()))
    set_stamp(msg.header, t_ns)
    msg.header.frame_id = RAIL_FRAME
    return msg


class EmSolverNode(Participant):
    """Adapter over an ElectromagneticModel of the core."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("em_solver", **kwargs)
        self.p = declare(self, PARAMS)
        cfg = load_rig_config(self.p["config_file"])
        self.model = create_model(self.p["model"] or cfg.electromagnetic.model, cfg)
        self.n = cfg.pads.count
        self.max_residual = 0.0
        self.unconverged = 0
        self._since = SinceLast()
        self.add_input("circuit", CircuitState, CIRCUIT_STATE)
        self.add_input("pads", PadState, PAD_STATE)
        self.state_pub = self.create_publisher(MagneticState, MAGNETIC_STATE.name,
                                               qos_of(MAGNETIC_STATE))
        self.state_messages = MessageRing(MagneticState)
        self.diagnostics = DiagnosticsReporter(self, f"magbrake em ({self.model.name})",
                                               self._diagnostics)
        self.get_logger().info(f"model {self.model.name} for {self.n} pads")
        # Warm up (JIT compilation of compiled models) before joining the exchange.
        self.model.evaluate(np.zeros(self.n), np.zeros((self.n, 6)))
        self.join()

    def _evaluate(self, tick: int, current_A: np.ndarray, pose: np.ndarray,
                  pose_rate: np.ndarray) -> MagneticState:
        start = time.perf_counter()
        state = self.model.evaluate(current_A, pose)
        msg = to_msg(state, self.model.name, tick, self.t_ns(tick), current_A, pose_rate,
                     time.perf_counter() - start, self.state_messages.at(tick))
        self.max_residual = max(self.max_residual, msg.solver.residual)
        self.unconverged += not msg.solver.converged
        return msg

    def ready(self, tick: int) -> bool:
        return self.has("circuit", tick) and self.has("pads", tick)

    def compute(self, tick: int) -> list[tuple[Any, Any]]:
        current = nparray(self.get("circuit", tick).pad_current_a)
        pads = self.get("pads", tick)
        pose, twist = nparray(pads.pose, (self.n, 6)), nparray(pads.twist, (self.n, 6))
        return [(self.state_pub, self._evaluate(tick, current, pose, twist))]

    def _diagnostics(self) -> tuple[int, str, dict[str, str]]:
        values = {**self.runtime.report(), "model": self.model.name,
                  "max_residual": f"{self.max_residual:.3e}", "unconverged": str(self.unconverged)}
        recent = self._since("unconverged", self.unconverged)  # WARN for the last period only
        if recent:
            return 1, f"model {self.model.name}: {recent} unconverged solves", values
        return 0, f"model {self.model.name}", values


def main(args: list[str] | None = None) -> None:
    spin_node(EmSolverNode, args)


if __name__ == "__main__":
    main()
