"""``magnetic_circuit``: a magnetic equivalent circuit of a U-shaped pad on the rail head.

The coil (N turns on the yoke) drives the core flux Φ_c through the pad iron (length l_c,
section A_c, saturating B-H curve). At the pole tips the flux splits into a leakage path
(constant permeance P_leak, pole to pole through air) and the useful path: pole A's air gap,
the rail head iron (l_r, A_r, its own B-H curve) and pole B's air gap, carrying Φ_g.

Each pole face is split into a front and a rear half along the rail (x), in parallel, so
pitch (γ, about z) and roll (α, about x) change the four sub-gaps differently and produce
moments. A sub-gap of local gap g has reluctance g / (μ0 A_eff(g)) with a fringing-widened
area A_eff = (a + k g)(b + k g). Every gap carries a residual gap g_0 (surface roughness,
paint) so that the reluctance stays finite at contact and the magnet holds the pad there
with a finite force, limited by saturation, as a real magnet does.

Solving: for a given current, one monotone scalar equation in Φ_g (the MMF balance
N i = U_core + U_gap + U_rail), by safeguarded Newton. Everything else follows in closed form:
ψ = N Φ_c; the energy W is the sum of the branch energies (exact integral of the B-H
interpolant); the generalised force at constant flux linkage is −½ Φ_g² ∂R_gap/∂q (the flux
split is stationary), which equals ∂W'/∂q at constant current; ∂ψ/∂i and ∂ψ/∂q come from
implicit differentiation of the MMF balance. Compiled with numba, vectorised over pads.
"""
from __future__ import annotations

import copy
from typing import Any

import numba
import numpy as np

from .. import _numba_cache  # noqa: F401  (numba's cache directory, before any kernel)
from ..errors import SolverError
from ..kernels import cos_sin
from ..materials import MU0, BHCurve, bh_scalar
from .base import ElectromagneticModel, MagneticState

__all__ = ["MagneticCircuitModel"]

_NEWTON_MAX_ITERATIONS = 60
_NEWTON_TOLERANCE_AT = 1e-9  # MMF residual tolerance [A-turns]
_MIN_LOCAL_GAP_FRACTION = 0.05  # local gap floor as a fraction of g_0, for deep penetration
OUT_COLUMNS = 21  # the compiled EM kernels' output layout (see _circuit_kernel)
# The compiled EM kernels' warm-start layout per pad (only this model uses it): Φ_g, |i|, y,
# α, γ of its last evaluation and ∂Φ_g/∂|i|, ∂Φ_g/∂(y, α, γ) there (see _circuit_kernel).
GUESS_COLUMNS = 9


@numba.njit(cache=True, inline="always")
def _gap_reluctance(g, a, b, k):
    """Reluctance [A/Wb] of one sub-gap and its derivative d/dg."""
    aa = a + k * g
    bb = b + k * g
    area = aa * bb
    d_area = k * (aa + bb)
    r = g / (MU0_ * area)
    dr = (area - g * d_area) / (MU0_ * area * area)
    return r, dr


MU0_ = MU0


@numba.njit(cache=True, inline="always")
def _circuit_kernel(current, pose, turns, residual_gap, pole_length, pole_width, pole_offset,
                    fringing, core_length, core_area, rail_length, rail_area, leakage,
                    core_b, core_h, core_s, core_w, rail_b, rail_h, rail_s, rail_w, guess, out):
    """Evaluate n pads; writes per pad into ``out`` (n, OUT_COLUMNS):
    0 ψ, 1 ∂ψ/∂i, 2:8 ∂ψ/∂pose, 8:14 generalised force, 14 W, 15 W', 16 iterations,
    17 residual, 18 B_core, 19 B_gap, 20 Φ_g (|MMF| convention). ``guess`` (n,
    GUESS_COLUMNS): each pad's last evaluation (Φ_g, |i|, y, α, γ, ∂Φ_g/∂|i|, ∂Φ_g/∂(y, α, γ);
    Φ_g <= 0 for none), updated here: Newton starts from its first-order prediction at this
    current and pose (closer than Φ_g itself by the step's first-order change, which saves
    Newton iterations), or from Φ_g if the prediction leaves the bracket, instead of many
    iterations from the bracket's middle."""
    n = current.shape[0]
    for p in range(n):
        i = current[p]
        y, alpha, gamma = pose[p, 1], pose[p, 3], pose[p, 5]
        ca, sa = cos_sin(alpha)
        cg, sg = cos_sin(gamma)
        half_len = 0.5 * pole_length[p]
        # Sub-gaps: pole A (z = +offset) and B (z = -offset), front/rear halves (x = ±len/4).
        # Local gap g = g0 + y + x sin γ − z sin α; ∂g/∂y = 1, ∂g/∂α = −z cos α, ∂g/∂γ = x cos γ.
        inv_pa = 0.0
        inv_pb = 0.0
        pa = 0.0
        pb = 0.0
        # ∂P/∂(y, α, γ) of each pole, as scalars (no per-call buffers: see kernels.py)
        dpa0 = dpa1 = dpa2 = dpb0 = dpb1 = dpb2 = 0.0
        g0 = residual_gap[p]
        for pole in range(2):
            z = pole_offset[p] if pole == 0 else -pole_offset[p]
            for half in range(2):
                xs = 0.5 * half_len if half == 0 else -0.5 * half_len
                g = g0 + y + xs * sg - z * sa
                floor = _MIN_LOCAL_GAP_FRACTION * g0
                slope_factor = 1.0
                if g < floor:  # deep penetration: hold the reluctance at its floor value
                    g = floor
                    slope_factor = 0.0
                r, dr = _gap_reluctance(g, half_len, pole_width[p], fringing)
                perm = 1.0 / r
                dperm_dg = -dr / (r * r) * slope_factor
                if pole == 0:
                    pa += perm
                    dpa0 += dperm_dg
                    dpa1 += dperm_dg * (-z * ca)
                    dpa2 += dperm_dg * (xs * cg)
                else:
                    pb += perm
                    dpb0 += dperm_dg
                    dpb1 += dperm_dg * (-z * ca)
                    dpb2 += dperm_dg * (xs * cg)
        inv_pa = 1.0 / pa
        inv_pb = 1.0 / pb
        r_gap = inv_pa + inv_pb
        dr_gap0 = -dpa0 * inv_pa * inv_pa - dpb0 * inv_pb * inv_pb
        dr_gap1 = -dpa1 * inv_pa * inv_pa - dpb1 * inv_pb * inv_pb
        dr_gap2 = -dpa2 * inv_pa * inv_pa - dpb2 * inv_pb * inv_pb

        mmf = turns[p] * i
        sign = 1.0
        if mmf < 0.0:
            sign = -1.0
            mmf = -mmf
        # Newton on Φ_g >= 0 for |MMF|; the residual is monotone increasing in Φ_g.
        lo = 0.0
        hi = mmf / r_gap  # with no iron and no leakage drop, Φ_g would be this large
        last = guess[p, 0]
        phi = last + (guess[p, 5] * (abs(i) - guess[p, 1]) + guess[p, 6] * (y - guess[p, 2])
                      + guess[p, 7] * (alpha - guess[p, 3]) + guess[p, 8] * (gamma - guess[p, 4]))
        if not (0.0 < last and 0.0 < phi < hi):
            phi = last if 0.0 < last < hi else 0.5 * hi
        residual = 0.0
        derivative = 1.0
        it = 0
        h_core = 0.0
        dh_core = 0.0
        w_core = 0.0
        h_rail = 0.0
        dh_rail = 0.0
        w_rail = 0.0
        phi_c = 0.0
        # it, after the loop: the last iteration's index (out[p, 16] counts iterations)
        for it in range(_NEWTON_MAX_ITERATIONS):  # noqa: B007
            h_rail, dh_rail, w_rail = bh_scalar(phi / rail_area[p], rail_b, rail_h, rail_s,
                                                rail_w)
            u_outer = phi * r_gap + h_rail * rail_length[p]
            phi_c = phi + leakage[p] * u_outer
            h_core, dh_core, w_core = bh_scalar(phi_c / core_area[p], core_b, core_h, core_s,
                                                core_w)
            residual = h_core * core_length[p] + u_outer - mmf
            du_outer = r_gap + dh_rail * rail_length[p] / rail_area[p]
            dphi_c = 1.0 + leakage[p] * du_outer
            derivative = dh_core * core_length[p] / core_area[p] * dphi_c + du_outer
            if abs(residual) < _NEWTON_TOLERANCE_AT * max(1.0, mmf * 1e-6):
                break
            if residual > 0.0:
                hi = phi
            else:
                lo = phi
            trial = phi - residual / derivative
            if trial <= lo or trial >= hi:
                trial = 0.5 * (lo + hi)  # bisection keeps the iteration bracketed
            phi = trial
        # Sensitivities (per unit of |MMF| sign convention, restored below).
        du_outer = r_gap + dh_rail * rail_length[p] / rail_area[p]
        dphi_c_dphi = 1.0 + leakage[p] * du_outer
        dphi_di = turns[p] / derivative
        out[p, 0] = sign * turns[p] * phi_c
        out[p, 1] = turns[p] * dphi_c_dphi * dphi_di
        for j in range(6):
            out[p, 2 + j] = 0.0
            out[p, 8 + j] = 0.0
        for q in range(3):  # y, α, γ: positions 1, 3, 5 of the pose
            dr_gap_q = dr_gap0 if q == 0 else (dr_gap1 if q == 1 else dr_gap2)
            # ∂r/∂q at fixed Φ_g, then ∂Φ_g/∂q = −(∂r/∂q)/(∂r/∂Φ_g) at constant current.
            dphi_c_dq_fixed = leakage[p] * phi * dr_gap_q
            dr_dq = dh_core * core_length[p] / core_area[p] * dphi_c_dq_fixed + phi * dr_gap_q
            dphi_dq = -dr_dq / derivative
            dpsi_dq = turns[p] * (dphi_c_dphi * dphi_dq + dphi_c_dq_fixed)
            out[p, 3 + 2 * q] = sign * dpsi_dq
            out[p, 9 + 2 * q] = -0.5 * phi * phi * dr_gap_q
            guess[p, 6 + q] = dphi_dq
        guess[p, 0] = phi
        guess[p, 1] = abs(i)
        guess[p, 2] = y
        guess[p, 3] = alpha
        guess[p, 4] = gamma
        guess[p, 5] = dphi_di
        u_outer = phi * r_gap + h_rail * rail_length[p]
        phi_l = leakage[p] * u_outer
        energy = (0.5 * phi * phi * r_gap + 0.5 * phi_l * phi_l / leakage[p]
                  + w_core * core_area[p] * core_length[p] + w_rail * rail_area[p] * rail_length[p])
        out[p, 14] = energy
        out[p, 15] = turns[p] * abs(i) * phi_c - energy
        out[p, 16] = it + 1
        out[p, 17] = abs(residual)
        out[p, 18] = sign * phi_c / core_area[p]
        out[p, 19] = sign * phi / (2.0 * half_len * pole_width[p])
        out[p, 20] = phi


@numba.njit(cache=True, inline="always")
def circuit_packed(current, pose, params, tables, guess, out):
    """:func:`_circuit_kernel` with the parameters packed as :meth:`MagneticCircuitModel.packed`
    lays them out (the common signature of the compiled EM kernels)."""
    nc = int(tables[0])
    nr = int(tables[1])
    c0 = 2
    r0 = 2 + 4 * nc
    _circuit_kernel(current, pose, params[:, 0], params[:, 1], params[:, 2], params[:, 3],
                    params[:, 4], params[0, 10], params[:, 5], params[:, 6], params[:, 7],
                    params[:, 8], params[:, 9],
                    tables[c0:c0 + nc], tables[c0 + nc:c0 + 2 * nc],
                    tables[c0 + 2 * nc:c0 + 3 * nc], tables[c0 + 3 * nc:c0 + 4 * nc],
                    tables[r0:r0 + nr], tables[r0 + nr:r0 + 2 * nr],
                    tables[r0 + 2 * nr:r0 + 3 * nr], tables[r0 + 3 * nr:r0 + 4 * nr], guess, out)


def state_from_packed(out: np.ndarray, stats: dict[str, Any] | None = None) -> MagneticState:
    """A MagneticState from the compiled EM kernels' output layout (copies)."""
    return MagneticState(
        flux_linkage_Wb=out[:, 0].copy(),
        incremental_inductance_H=out[:, 1].copy(),
        dflux_dpose=out[:, 2:8].copy(),
        force_N=out[:, 8:11].copy(),
        moment_Nm=out[:, 11:14].copy(),
        energy_J=out[:, 14].copy(),
        coenergy_J=out[:, 15].copy(),
        stats=stats or {},
    )


class MagneticCircuitModel(ElectromagneticModel):
    """Magnetic equivalent circuit of the pad and rail (see the module docstring)."""

    name = "magnetic_circuit"

    def __init__(self, pads: int, *, turns, residual_gap_m, pole_length_m, pole_width_m,
                 pole_offset_m, fringing_factor, core_length_m, core_area_m2, rail_length_m,
                 rail_area_m2, leakage_permeance_H, core_bh: BHCurve, rail_bh: BHCurve) -> None:
        super().__init__(pads)

        def per_pad(value) -> np.ndarray:
            return np.ascontiguousarray(np.broadcast_to(np.asarray(value, float), (pads,)))

        self.params = {
            "turns": per_pad(turns), "residual_gap": per_pad(residual_gap_m),
            "pole_length": per_pad(pole_length_m), "pole_width": per_pad(pole_width_m),
            "pole_offset": per_pad(pole_offset_m), "core_length": per_pad(core_length_m),
            "core_area": per_pad(core_area_m2), "rail_length": per_pad(rail_length_m),
            "rail_area": per_pad(rail_area_m2), "leakage": per_pad(leakage_permeance_H),
        }
        self.fringing = float(fringing_factor)
        self.core_bh = core_bh
        self.rail_bh = rail_bh
        self._out = np.zeros((pads, OUT_COLUMNS))
        self._guess = np.zeros((pads, GUESS_COLUMNS))  # the last call's: Newton's warm start
        self._packed: tuple[np.ndarray, np.ndarray] | None = None

    def copy_for_run(self) -> "MagneticCircuitModel":
        """A copy with its own warm start and output buffer (the run state); the parameters and
        B-H curves, fixed once built, are shared."""
        run = copy.copy(self)
        run._out, run._guess = self._out.copy(), self._guess.copy()
        return run

    def evaluate(self, current_A, pose) -> MagneticState:
        i, x = self._as_inputs(current_A, pose, self.pads)
        out = self._out
        if self._packed is None:  # the parameters are fixed once the model is used
            self._packed = self.packed()
        circuit_packed(np.ascontiguousarray(i), np.ascontiguousarray(x), *self._packed,
                       self._guess, out)
        if not np.all(np.isfinite(out[:, :16])):
            raise SolverError("magnetic_circuit: non-finite result (check the pad parameters)")
        unconverged = out[:, 16] >= _NEWTON_MAX_ITERATIONS
        if np.any(unconverged):
            raise SolverError(
                f"magnetic_circuit: MMF balance did not converge for pads "
                f"{(np.nonzero(unconverged)[0] + 1).tolist()} (residual {out[:, 17].max():.3g} A)")
        return state_from_packed(out, {
            "iterations": int(out[:, 16].max()), "residual_At": float(out[:, 17].max()),
            "core_flux_density_T": out[:, 18].copy(), "gap_flux_density_T": out[:, 19].copy()})

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """(parameters (n, 11), tables) as :func:`circuit_packed` takes them."""
        p = self.params
        columns = ["turns", "residual_gap", "pole_length", "pole_width", "pole_offset",
                   "core_length", "core_area", "rail_length", "rail_area", "leakage"]
        params = np.column_stack([p[c] for c in columns] + [np.full(self.pads, self.fringing)])
        core, rail = self.core_bh.tables(), self.rail_bh.tables()
        tables = np.concatenate([[core[0].size, rail[0].size], *core, *rail]).astype(float)
        return np.ascontiguousarray(params), tables

    def describe(self) -> dict[str, Any]:
        p = self.params
        return {"model": self.name, "core_bh": self.core_bh.name, "rail_bh": self.rail_bh.name,
                "residual_gap_m": float(p["residual_gap"][0]),
                "leakage_permeance_H": float(p["leakage"][0]), "fringing_factor": self.fringing}
