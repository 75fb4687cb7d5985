"""Linear iron, small gap: the FEM against the magnetic-circuit formula.

Circuit: two gaps g in series with the iron path, R = (2 g + l_fe/μr) / (μ0 A), so
L_gap = N² / R and F = -½ i² dL/dg (attracting, negative y). The coil's leakage inductance
does not depend on the gap, so the inductance is compared through its gap-dependent part
ΔL = L(1.05 g) - L(g). Error sources, hence the stated tolerance: fringing (∝ g / w_pole) and
the approximate iron path l_fe (∝ l_fe / (μr 2 g)); both shrink as μr rises and the gap closes.
"""
from __future__ import annotations

import pytest

from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, maxwell_force, pad_geometry
from magbrake_sim.materials import MU0

CURRENT_A = 5.0
GAP_STEP = 1.05


def _iron_path_m(p: PadGeometry) -> float:
    # down a pole, across the yoke, up the other pole; across the rail head and into it
    return 2 * (p.pole_height_m + p.yoke_height_m / 2) + 2 * (p.slot_width_m + p.pole_width_m) \
        + p.pole_width_m


def tolerance(p: PadGeometry, mu_r: float, gap_m: float) -> float:
    """Stated tolerance: 25 % of the iron-path term plus one fringing width g / w_pole."""
    return 0.25 * _iron_path_m(p) / (mu_r * 2 * gap_m) + gap_m / p.pole_width_m


CASES = [(100.0, 0.003), (1000.0, 0.001), (10000.0, 0.0005)]  # towards the circuit's limit


@pytest.fixture(scope="module")
def deviations(coarse) -> dict:
    """Per case: the FEM's relative deviation from the circuit in force and in ΔL."""
    out = {}
    for mu_r, gap_m in CASES:
        p = PadGeometry(pad_mu_r=mu_r, rail_mu_r=mu_r, **{**coarse, "min_size_m": 0.003})
        A, N, lfe = p.pole_area_m2, p.turns, _iron_path_m(p)

        def circuit_L(g, A=A, N=N, lfe=lfe, mu_r=mu_r):
            return MU0 * N ** 2 * A / (2 * g + lfe / mu_r)

        circuit_F = -0.5 * CURRENT_A ** 2 * MU0 * N ** 2 * A * 2 / (2 * gap_m + lfe / mu_r) ** 2
        prob = MagnetostaticProblem(pad_geometry(p, gap_m), p.mesh_controls())
        sol = prob.solve({"winding": CURRENT_A})
        # the gap-dependent inductance: move the pad up by mesh deformation (same topology)
        moved = prob.moved("pad", [0, (GAP_STEP - 1) * gap_m, 0, 0, 0, 0]).solve(
            {"winding": CURRENT_A})
        dL = (moved.flux_linkage_Wb("winding") - sol.flux_linkage_Wb("winding")) / CURRENT_A
        dL_circuit = circuit_L(GAP_STEP * gap_m) - circuit_L(gap_m)
        force = maxwell_force(sol, "pad").force_N[1]
        out[mu_r, gap_m] = (force / circuit_F - 1, dL / dL_circuit - 1, tolerance(p, mu_r, gap_m))
    return out


@pytest.mark.parametrize("mu_r,gap_m", CASES)
def test_force_and_inductance_match_circuit(mu_r: float, gap_m: float, deviations) -> None:
    force_error, dL_error, tol = deviations[mu_r, gap_m]
    assert abs(force_error) < tol, (force_error, tol)
    assert abs(dL_error) < tol, (dL_error, tol)


def test_fem_approaches_the_circuit_as_its_assumptions_hold(deviations) -> None:
    """Stiffer iron and a closing gap shrink both error sources (the iron path's share of the
    reluctance, fringing): the FEM's deviation from the circuit must shrink along the cases,
    in force and in ΔL."""
    for k in (0, 1):
        errors = [abs(deviations[case][k]) for case in CASES]
        assert all(a > b for a, b in zip(errors[:-1], errors[1:], strict=True)), errors
