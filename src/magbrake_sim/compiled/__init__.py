"""``method="compiled"``: the coupled rig (circuit, EM model, 6-DOF pads, actuator law)
integrated in numba, for EM models that provide a compiled kernel (magnetic_circuit, lumped,
table and the default configuration's flux_map).

Method: the Rosenbrock-W triple of Shampine and Reichelt (MATLAB's ode23s): L-stable,
second order for *any* Jacobian approximation W (so a Jacobian may be reused over many
steps), an embedded third-order error estimate, first-same-as-last (two right-hand sides per
step) and a C1-accurate dense output. ∂f/∂t, which unlike the Jacobian is renewed at every
step (the forcing moves with t), is exact and costs no right-hand side: only the supply
set-point and the actuator law depend on t. Per step it solves three linear systems with
W = I − h d J, d = 1/(2 + √2). The Jacobian is the per-pad block (14 × 14: current,
temperature, 12 mechanical states) by finite differences, every pad at once, plus the only
coupling between pads, the rank-1 common-resistance term −R_c/L_k of the parallel circuit,
handled exactly by Sherman–Morrison: the cost is linear in the number of distinct pads
(identical pads in parallel are integrated once with their multiplicity: groups.PadGroups).
The block's position rows are exactly ṙ = v, θ̇ = ω, so W is solved on an 8 × 8 system per
pad (linalg.py).

A second-order method with error control takes far fewer steps than the fixed-step
partitioned scheme (first order) at the stiff integrator's accuracy (benchmarks/results_core.md
compares them).

Every physics formula comes from the shared kernels (EM models' packed kernels, circuit
``parallel_rates``, mechanics ``kinematics``/``applied_loads``/``contact_loads``); this package
holds the integrator, the event location and the output sampling. The sequence's state
machine stays in Python (:class:`magbrake_sim.sequence.TestSequence`): a compiled segment stops
at the first instant (bisection on the dense output, to ``EVENT_RESOLUTION_S``) at which a
watched observable could trigger a transition (force-mode pad gap above the detachment gap,
steady current in the contact phase, a contact change while lowering); the driver then asks
the sequence (``probe``/``update``) and restarts. Contact loss instants (the detachment time)
are located per pad inside the segment without stopping. Output rows of steps that hold two
or more take their loads from one midpoint evaluation per step (rows.py, ``EXACT_ROWS``).

Modules: layout (the packed model, work arrays and every index, by name), rhs (right-hand
side, Jacobian, ∂f/∂t), linalg (block LU and Sherman–Morrison), step (one Rosenbrock-W step,
dense output), rows (output rows), segment (the compiled loop and its helpers), groups
(identical pads), driver (Python: checks, sequence transitions, results).
"""
from __future__ import annotations

from ..errors import ModelError, SolverError  # noqa: F401  (raised here; callers catch them)
from .driver import check_supported, compiled_em, run_compiled
from .groups import GROUP_TOLERANCE
from .segment import EVENT_RESOLUTION_S

__all__ = ["run_compiled", "compiled_em", "check_supported", "EVENT_RESOLUTION_S",
           "EXACT_ROWS", "GROUP_TOLERANCE"]

# Output rows: False (default) interpolates the loads of steps holding two or more rows from
# one evaluation at the step midpoint (see rows.py); True evaluates every row exactly on the
# dense output (the reference, for tests and benchmarks). Read by each run.
EXACT_ROWS = False
