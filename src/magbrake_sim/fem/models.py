"""Electromagnetic models from the complete model: ``flux_map`` (tables) and ``fem`` (solved at
every call).

``FluxMapModel`` interpolates the co-energy W'(i, y) with a bicubic spline (C², in i and in
s = log(y + y_s)) and takes ψ = ∂W'/∂i, F_y = ∂W'/∂y, L_inc = ∂²W'/∂i², ∂ψ/∂y = ∂²W'/∂i∂y,
so force and flux linkage stay energy-consistent by construction (reciprocity holds exactly
for the interpolant). The grid is mirrored to negative currents (W' is even in i). With a
moment map (:class:`magbrake_sim.fem.tables.MomentMap`) the co-energy gets the pitch (γ) and
roll (α) terms A(i, s) φ2(u) + B(i, s) φ4(u) of each axis, u = θ / θ_max(y) (the map's tilt
range), A and B bicubic splines fitted through the map's two tilt nodes, so the moments are
M = ∂W'/∂θ and ∂ψ/∂θ = ∂M/∂i (the formulas: :mod:`magbrake_sim.em.flux_map_kernel`).
Without one, the angles do not enter and the moments are zero; x and z never enter (force x,
z zero).

Both models take the mechanics' gap y (0 at contact) and solve the pad at the air gap
y + ``contact_gap_m`` (:func:`magbrake_sim.fem.pad.air_gap_m`: the residual air of the
touching rough faces, like the magnetic circuit's g0), so F(y) and ψ(y) are smooth from
contact on and the maps' rows and ``fem`` answer the same question at every gap.

``FemModel`` solves the pad at each pad's current and pose: identical pads (same current and
pose within ``reuse_rtol``) are solved once; each pose keeps a reference mesh that is
deformed for nearby poses (warm start from the previous solution, chord iterations with the
previous tangent factor) and remeshed when the gap changes by more than ``remesh_fraction``
(a remesh with the same grid shape and DOFs warm-starts from the latest solution and factor).
L_inc and ∂A/∂i come from one tangent solve by conjugate gradients preconditioned with
Newton's last factor (no factorisation at the solution; tolerance ``tangent_cg_rtol``,
default solver.TANGENT_CG_RTOL), and force and ∂(F, M)/∂i from one pass over the enclosure,
whose rigidly moved cells keep the reference mesh's curls. Newton and the CG start from the
secant extrapolation of the last two solves (A and ∂A/∂i); a chord solve that needed more than
``CHORD_REFRESH_STEPS`` steps factorises the tangent at its solution for the next steps. A
step whose pose equals the last solve's (in contact: the same residual air gap) and whose
current is within ``step_reuse_rtol`` of it takes that solve's results updated to first
order in the current (test/fem/test_reuse.py states and checks the tolerances of every
reuse, including ``remesh_fraction=1.5`` against remeshing at 0.25).
∂ψ/∂x comes from reciprocity, ∂(F, M)/∂i of the linearised Maxwell stress along ∂A/∂i
(``pose_derivatives="difference"``: a difference of ψ over a second solve instead).
"""
from __future__ import annotations

from typing import Any

import numpy as np
from scipy.interpolate import RectBivariateSpline

from ..em.base import ElectromagneticModel, MagneticState
from ..em.flux_map_kernel import combine, flux_map_packed, pack_tables, power_basis_tables
from ..em.magnetic_circuit import OUT_COLUMNS, state_from_packed
from ..errors import ModelError
from .io import pad_from_config
from .mesh import build_mesh
from .pad import PadGeometry, air_gap_m, pad_geometry
from .post import maxwell_force_and_derivative
from .problem import MagnetostaticProblem, Solution
from .solver import TANGENT_CG_RTOL
from .tables import (
    DEFAULT_GRID,
    TILT_AXES,
    FluxForceMap,
    MomentMap,
    TableGrid,
    cached_map,
    cached_moment_map,
)

__all__ = ["FluxMapModel", "FemModel", "flux_map_from_config", "fem_from_config"]

_LOG_SHIFT_M = 2e-4  # y_s in s = log(y + y_s): resolves the sub-millimetre range
# FemModel: a chord solve taking more steps than this factorises the tangent at its solution
CHORD_REFRESH_STEPS = 8  # chosen on the in-loop window (benchmarks/results_fem.md)
PREDICTOR_MAX = 2.0  # secant extrapolation of Newton's start: at most this many last steps
IDENTICAL_POSE_ATOL = 1e-12  # [m, rad] pads whose poses differ by less are solved once
SYMMETRY_SNAP = 1e-12  # [m, rad] pose components below this are zero (keeps the symmetry)


def _same_dofs(a: MagnetostaticProblem, b: MagnetostaticProblem) -> bool:
    """Same grid shape and free edges, hence the same DOF numbering."""
    return a.shared.free is b.shared.free or (a.mesh.shape == b.mesh.shape and np.array_equal(
        a.shared.free, b.shared.free))


class FluxMapModel(ElectromagneticModel):
    name = "flux_map"
    energy_consistent = True
    stateless = True  # read-only tables and splines

    def __init__(self, pads: int, pad: PadGeometry | None = None,
                 grid: TableGrid = DEFAULT_GRID, fmap: FluxForceMap | None = None,
                 progress=None, moments: MomentMap | None = None) -> None:
        super().__init__(pads)
        self.pad = pad or PadGeometry()
        self.fmap = fmap if fmap is not None else cached_map(self.pad, grid, progress)
        self.moments = moments
        i = self.fmap.current_A
        y = self.fmap.gap_m
        if i[0] != 0.0:
            raise ModelError("flux map must start at zero current")
        self._s = np.log(y + _LOG_SHIFT_M)
        self._splines = [self._spline(i, y, self.fmap.coenergy_J)]
        if moments is not None:
            self._splines += self._tilt_splines(moments)
        self.i_max = float(i[-1])
        self.y_range = (float(y[0]), float(y[-1]))
        self._packed = self.packed()  # the compiled kernel's inputs

    @staticmethod
    def _spline(i: np.ndarray, y: np.ndarray, W: np.ndarray) -> RectBivariateSpline:
        """Bicubic interpolating spline of W(i, s) over the grid mirrored to negative currents."""
        ii = np.concatenate([-i[:0:-1], i])
        WW = np.concatenate([W[:0:-1], W], axis=0)
        return RectBivariateSpline(ii, np.log(y + _LOG_SHIFT_M), WW, kx=3, ky=3, s=0)

    def _tilt_splines(self, m: MomentMap) -> list[RectBivariateSpline]:
        """A and B of pitch, then of roll: ΔW'(u) = A u² + B u⁴ through the tilt nodes."""
        f = self.fmap
        if m.current_A[0] != 0.0 or m.current_A[-1] != f.current_A[-1] or \
                m.gap_m[0] != f.gap_m[0] or m.gap_m[-1] != f.gap_m[-1]:
            raise ModelError(f"moment map {m.meta.get('key')}: expected the flux map's current "
                             f"range 0-{f.current_A[-1]} A and gap range {f.gap_m[0]}-"
                             f"{f.gap_m[-1]} m, found {m.current_A[0]}-{m.current_A[-1]} A, "
                             f"{m.gap_m[0]}-{m.gap_m[-1]} m")
        if m.meta.get("pad") != self.pad.to_dict():
            raise ModelError(f"moment map {m.meta.get('key')}: computed for another pad")
        u1 = float(m.fractions[1])
        out = []
        for a in range(len(TILT_AXES)):
            d1 = m.coenergy_J[a, :, :, 1] - m.coenergy_J[a, :, :, 0]
            d2 = m.coenergy_J[a, :, :, 2] - m.coenergy_J[a, :, :, 0]
            B = (d1 - d2 * u1 ** 2) / (u1 ** 4 - u1 ** 2)
            out += [self._spline(m.current_A, m.gap_m, d2 - B),
                    self._spline(m.current_A, m.gap_m, B)]
        return out

    def describe(self) -> dict[str, Any]:
        return {"model": self.name, "key": self.fmap.meta.get("key"),
                "moments": None if self.moments is None else self.moments.meta.get("key"),
                "currents_A": [float(self.fmap.current_A[0]), self.i_max],
                "gaps_m": list(self.y_range)}

    def _tilt_params(self) -> tuple[float, float, float, float, float] | None:
        if self.moments is None:
            return None
        meta = self.moments.meta
        r_pitch, r_roll = meta["tilt_radius_m"]
        return (r_pitch, r_roll, meta["tilt_fraction"], meta["tilt_cap_rad"],
                self.pad.contact_gap_m)

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(parameters (n, 1), tables) as the compiled kernel
        :func:`magbrake_sim.em.flux_map_kernel.flux_map_packed` takes them."""
        tables = []
        for spline in self._splines:
            knots_i, knots_s, coefficients = spline.tck
            if tuple(spline.degrees) != (3, 3):
                raise ValueError("the compiled flux-map kernel evaluates bicubic splines only")
            tables.append(power_basis_tables(knots_i, knots_s, coefficients, self.i_max,
                                             self.y_range, _LOG_SHIFT_M))
        return np.zeros((self.pads, 1)), pack_tables(tables, self._tilt_params())

    def evaluate(self, current_A, pose) -> MagneticState:
        """The compiled kernel (em/flux_map_kernel.py): the same splines and continuation as
        :meth:`evaluate_reference`, equal to it to 1e-10 (test), ~6× cheaper per call."""
        i, x = self._as_inputs(current_A, pose, self.pads)
        out = np.empty((self.pads, OUT_COLUMNS))
        flux_map_packed(np.ascontiguousarray(i), np.ascontiguousarray(x), *self._packed,
                        np.zeros(self.pads), out)
        return state_from_packed(out, {"model": self.name})

    def evaluate_reference(self, current_A, pose) -> MagneticState:
        """The model with scipy's splines (the reference the kernel's power basis and interval
        search are tested against; the derivatives are combined by the kernel's
        :func:`~magbrake_sim.em.flux_map_kernel.combine`)."""
        i, x = self._as_inputs(current_A, pose, self.pads)
        ic = np.clip(i, -self.i_max, self.i_max)
        s = np.log(np.clip(x[:, 1], *self.y_range) + _LOG_SHIFT_M)
        orders = ((0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1))
        jets = np.array([[spline.ev(ic, s, dx=a, dy=b) for a, b in orders]
                         for spline in self._splines])  # (splines, 6, n)
        out = np.empty((self.pads, OUT_COLUMNS))
        tables = self._packed[1]
        for p in range(self.pads):
            jet = [tuple(float(v) for v in jets[k, :, p]) for k in range(len(self._splines))]
            jet += [jet[0]] * (5 - len(jet))  # not read without moments
            combine(float(i[p]), float(x[p, 1]), float(x[p, 3]), float(x[p, 5]), *jet, tables,
                    p, out)
        return state_from_packed(out, {"model": self.name})


class FemModel(ElectromagneticModel):
    """The complete model at every call (steady state within the step)."""

    name = "fem"
    energy_consistent = True

    def __init__(self, pads: int, pad: PadGeometry | None = None, *,
                 remesh_fraction: float = 0.25, reuse_rtol: float = 1e-9,
                 pose_derivatives: bool | str = True, fd_step_m: float = 2e-6,
                 rtol: float = 2.5e-6, exact_inductance: bool = True,
                 warm_remesh: bool = True, step_reuse_rtol: float = 1e-5,
                 predictor: bool = True, compiled: bool = True,
                 tangent_cg_rtol: float = TANGENT_CG_RTOL) -> None:
        super().__init__(pads)
        self.pad = pad or PadGeometry()
        self.remesh_fraction = remesh_fraction
        self.reuse_rtol = reuse_rtol
        self.pose_derivatives = pose_derivatives
        self.fd_step_m = fd_step_m
        self.rtol = rtol
        # False: ∂ψ/∂i from the last factor Newton used (at most one iterate, or one time
        # step for chord-converged solves, old) instead of a fresh factorisation at the
        # solution; benchmarks/results_fem.md gives the change
        self.exact_inductance = exact_inductance
        self._problems: dict[tuple, MagnetostaticProblem] = {}  # reference meshes
        self._last: dict[tuple, Solution] = {}  # previous solution on each reference mesh
        self._latest: Solution | None = None
        self._history: list[tuple[float, np.ndarray, Solution]] = []  # the last two solves
        # a remesh of the same topology starts from the latest solution and factor
        self.warm_remesh = warm_remesh
        # a pose equal to the last solve's (in contact: the same residual air gap) and a current
        # within step_reuse_rtol of its current: that solve's results, updated to first order
        # in the current (exact derivatives L_inc, ∂(F, M)/∂i); 0 = always solve
        self.step_reuse_rtol = step_reuse_rtol
        # Newton starts from the secant extrapolation of the last two solves (else the last)
        self.predictor = predictor
        # the compiled split residual (False: the numpy forms over every cell, the reference)
        self.compiled = compiled
        self.tangent_cg_rtol = tangent_cg_rtol  # CG tangent solves' relative residual
        self._anchor: tuple[float, np.ndarray, dict[str, Any]] | None = None
        self.stats = {"solves": 0, "newton_iterations": 0, "remeshes": 0, "step_reuses": 0}

    def describe(self) -> dict[str, Any]:
        return {"model": self.name, "pad": self.pad.to_dict()}

    @staticmethod
    def _symmetry(pose: np.ndarray) -> str:
        """The smallest model that the pose keeps symmetric (see motion.check_pose_symmetry)."""
        x, _, z, a, b, g = pose
        if x == 0 and z == 0 and a == 0 and b == 0 and g == 0:
            return "quarter"
        if z == 0 and a == 0 and b == 0:
            return "half"
        return "full"

    def _reference(self, pose: np.ndarray) -> tuple[tuple, MagnetostaticProblem, np.ndarray]:
        sym = self._symmetry(pose)
        y = float(pose[1])  # the air gap (see _solve_one)
        best = None
        for key, prob in self._problems.items():
            if key[0] == sym and abs(y - key[1]) <= self.remesh_fraction * key[1]:
                if best is None or abs(y - key[1]) < abs(y - best[0][1]):
                    best = (key, prob)
        if best is None:
            pad = self.pad.replace(symmetry=sym)
            key = (sym, y)
            geo, controls = pad_geometry(pad, y), pad.mesh_controls()
            mesh = build_mesh(geo, controls)
            # a remesh of the same topology keeps the gauge, pattern and ordering
            shared = next((s for s in (p.shared.for_mesh(mesh, p.mesh)
                                       for p in self._problems.values()) if s), None)
            best = (key, MagnetostaticProblem(geo, controls, mesh=mesh, shared=shared))
            self._problems[key] = best[1]
            self.stats["remeshes"] += 1
        key, prob = best
        rel = np.array(pose, float)
        rel[1] = y - key[1]
        return key, prob, rel

    def _predict(self, last: Solution, current: float, pose: np.ndarray
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Newton's start and the CG starts of the unit solutions K_t⁻¹ f (∂A/∂i): the last
        solve's, extrapolated along the secant of the last two solves when they and this one
        share the DOF numbering (projection of the input change (i, pose) on the previous
        one, at most ``PREDICTOR_MAX`` times it). Only the starts change: the solve and the
        CG converge to the same tolerances."""
        t = self._secant_step(last, current, pose)
        if t == 0.0:
            return last.a, dict(last._unit)
        s1 = self._history[0][2]
        units = {n: u + t * (u - s1._unit[n]) if n in s1._unit else u
                 for n, u in last._unit.items()}
        return last.a + t * (last.a - s1.a), units

    def _secant_step(self, last: Solution, current: float, pose: np.ndarray) -> float:
        """The extrapolation factor of :meth:`_predict` (0: no extrapolation)."""
        if not self.predictor or len(self._history) < 2 or self._history[-1][2] is not last:
            return 0.0
        (i1, p1, s1), (i2, p2, s2) = self._history
        if not _same_dofs(s1.problem, last.problem):
            return 0.0
        scale = np.concatenate([[max(abs(i2), 1e-9)], np.full(3, max(p2[1], 1e-4)),
                                np.full(3, 1e-3)])
        q1, q2 = np.concatenate([[i1], p1]) / scale, np.concatenate([[i2], p2]) / scale
        q = np.concatenate([[current], pose]) / scale
        d_old = q2 - q1
        n2 = float(d_old @ d_old)
        if n2 == 0.0:
            return 0.0
        return float(np.clip((q - q2) @ d_old / n2, 0.0, PREDICTOR_MAX))

    def _step_reuse(self, current: float, pose: np.ndarray) -> dict[str, Any] | None:
        """The last solve's results at ``current`` if the pose is the same and the current
        within ``step_reuse_rtol`` of its current (first-order update; the neglected terms
        are of relative size step_reuse_rtol in L_inc and ∂ψ/∂x, its square in ψ, F, W')."""
        if self._anchor is None or not self.step_reuse_rtol or self.pose_derivatives in (
                False, "difference"):
            return None
        i0, pose0, res = self._anchor
        di = current - i0
        if not np.array_equal(pose, pose0) or abs(di) > self.step_reuse_rtol * abs(i0) \
                or i0 == 0.0:
            return None
        out = dict(res)
        out["psi"] = res["psi"] + res["L"] * di
        out["force"] = res["force"] + res["dpsi"][:3] * di  # ∂F/∂i = ∂ψ/∂x (reciprocity)
        out["moment"] = res["moment"] + res["dpsi"][3:] * di
        out["Wc"] = res["Wc"] + res["psi"] * di + 0.5 * res["L"] * di * di
        out["W"] = current * out["psi"] - out["Wc"]
        out["iterations"] = 0
        self.stats["step_reuses"] += 1
        return out

    def _solve_one(self, current: float, pose: np.ndarray) -> dict[str, Any]:
        pose = np.array(pose, float)
        pose[1] = air_gap_m(self.pad, float(pose[1]))  # from here on pose[1] is the air gap
        # round-off of the mechanics (1e-30 m, rad) must not cost a full model: components
        # below SYMMETRY_SNAP are zero (their effect, ~SYMMETRY_SNAP / gap relative, is far
        # below the Newton tolerance)
        small = np.abs(pose) < SYMMETRY_SNAP
        small[1] = False
        pose[small] = 0.0
        reused = self._step_reuse(current, pose)
        if reused is not None:
            return reused
        key, ref, rel = self._reference(pose)
        prob = ref if not np.any(rel) else ref.moved("pad", rel)
        last = self._last.get(key)
        if last is None and self.warm_remesh and self._latest is not None:
            # a new reference mesh of the same topology (same grid shape and free edges, so
            # the same DOF numbering): start from the latest solution and its factor
            prev = self._latest
            if _same_dofs(prev.problem, prob):
                last = prev
                self.stats["warm_remeshes"] = self.stats.get("warm_remeshes", 0) + 1
        a0, unit_guess = (None, {}) if last is None else self._predict(last, current, pose)
        # chord factor: the exact tangent's at the last solution if it was factorised, else
        # the (older) one that preconditioned its tangent solves
        reuse = None if last is None else (last._factor or last._precond)
        sol = prob.solve({"winding": current}, a0=a0, rtol=self.rtol, reuse=reuse,
                         compiled=self.compiled, tangent_rtol=self.tangent_cg_rtol)
        sol.unit_guess = unit_guess  # CG starts for ∂A/∂i (same DOFs)
        chord_steps = len(sol.newton.residuals) - 1
        if sol.newton.iterations == 0 and chord_steps > CHORD_REFRESH_STEPS \
                and self.exact_inductance:
            # the chord factor has gone stale: factorise the exact tangent at the solution,
            # which serves L_inc and ∂A/∂i directly and chord-starts the next steps
            sol.tangent_factor()
            self.stats["chord_refreshes"] = self.stats.get("chord_refreshes", 0) + 1
        self.stats["solves"] += 1
        self.stats["newton_iterations"] += sol.newton.iterations
        self.stats["residual_evaluations"] = (self.stats.get("residual_evaluations", 0)
                                              + len(sol.newton.residuals))
        self._history = [h for h in self._history[-1:]] + [(current, pose, sol)]
        if not self.exact_inductance and sol._factor is None \
                and sol.newton.last_factor is not None:
            sol._factor = sol.newton.last_factor
        L = sol.incremental_inductance_H()["winding"]["winding"]
        self._last[key] = sol
        self._latest = sol
        reciprocity = bool(self.pose_derivatives) and self.pose_derivatives != "difference"
        mst, dF = maxwell_force_and_derivative(
            sol, "pad", sol.dflux_dcurrent_solution("winding") if reciprocity else None)
        out: dict[str, Any] = {
            "psi": sol.flux_linkage_Wb("winding"), "L": L, "force": mst.force_N,
            "moment": mst.moment_Nm, "W": sol.energy_J(), "Wc": sol.coenergy_J(),
            "dpsi": np.zeros(6), "iterations": sol.newton.iterations,
            "residual": sol.newton.residuals[-1]}
        if self.pose_derivatives == "difference" and current != 0.0:
            # ∂ψ/∂y by a one-sided difference (a second, chord-iterated solve); the step
            # scales with the gap and the residual must be far below the change it measures
            step = max(self.fd_step_m, 1e-3 * float(pose[1]))
            rel2 = rel.copy()
            rel2[1] += step
            up = ref.moved("pad", rel2).solve({"winding": current}, a0=sol.a,
                                              rtol=min(self.rtol, 1e-10),
                                              reuse=sol.tangent_factor())
            out["dpsi"][1] = (up.flux_linkage_Wb("winding") - out["psi"]) / step
        elif self.pose_derivatives:
            # reciprocity ∂ψ/∂x = ∂(F, M)/∂i: linearised Maxwell stress along ∂A/∂i, which
            # the inductance solve already gave (one back-substitution, no second solve)
            assert dF is not None  # reciprocity asked for the derivative
            out["dpsi"] = np.concatenate([dF.force_N, dF.moment_Nm])
        self._anchor = (current, pose, out)
        return out

    def evaluate(self, current_A, pose) -> MagneticState:
        i, x = self._as_inputs(current_A, pose, self.pads)
        n = self.pads
        psi, L, W, Wc = (np.zeros(n) for _ in range(4))
        force, moment, dflux = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 6))
        done: list[tuple[float, np.ndarray, dict]] = []
        iterations = []
        for k in range(n):
            hit = None
            for ci, cp, res in done:  # identical-pad reuse
                scale = max(abs(ci), 1e-12)
                if abs(ci - i[k]) <= self.reuse_rtol * scale and float(
                        np.max(np.abs(cp - x[k]))) <= IDENTICAL_POSE_ATOL:
                    hit = res
                    break
            if hit is None:
                hit = self._solve_one(float(i[k]), x[k])
                done.append((float(i[k]), x[k].copy(), hit))
                iterations.append(hit["iterations"])
            psi[k], L[k], W[k], Wc[k] = hit["psi"], hit["L"], hit["W"], hit["Wc"]
            force[k], moment[k], dflux[k] = hit["force"], hit["moment"], hit["dpsi"]
        return MagneticState(psi, L, dflux, force, moment, W, Wc,
                             {"model": self.name, "unique_solves": len(done),
                              "newton_iterations": iterations})


def flux_map_from_config(cfg) -> FluxMapModel:
    """The ``flux_map`` model for a rig configuration (the registry's factory): the pad built
    from the configuration, its flux map from the cache or the shipped tables (computed, with
    progress on stderr, on first use for another pad) and its moment map if one is shipped or
    cached (``magbrake fem table --moments`` computes it; without one, no moments)."""
    from .tables import _progress  # the maps are computed with progress on stderr
    pad = pad_from_config(cfg)
    return FluxMapModel(cfg.pads.count, pad, progress=_progress,
                        moments=cached_moment_map(pad, progress=None, compute=False))


def fem_from_config(cfg) -> FemModel:
    """The ``fem`` model for a rig configuration: the pad of ``electromagnetic.fem.pad`` on the
    in-loop mesh ``electromagnetic.fem.mesh`` (coarser than the maps'; it does not enter their
    cache key), with the FemModel options given in ``electromagnetic.fem`` (the schema:
    :class:`magbrake_sim.config.FemConfig`)."""
    fem = cfg.electromagnetic.fem
    pad = pad_from_config(cfg).replace(**fem.mesh.model_dump(exclude_none=True))
    return FemModel(cfg.pads.count, pad, **fem.model_dump(exclude={"pad", "mesh"},
                                                          exclude_none=True))
