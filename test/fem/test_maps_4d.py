"""The flux_map model with a moment map: ψ, F and the pitch and roll moments from one
co-energy W'(i, y, α, γ), checked by finite differences of that co-energy, and the map
against direct solves of the complete model between its nodes (a coarse map built here on the
in-loop mesh, about a minute)."""
from __future__ import annotations

import numpy as np
import pytest

from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, air_gap_m, pad_geometry
from magbrake_sim.fem.models import FluxMapModel
from magbrake_sim.fem.post import maxwell_force
from magbrake_sim.fem.tables import (
    TILT_AXES,
    MomentGrid,
    MomentMap,
    SolvePoint,
    TableGrid,
    compute_map,
    compute_moment_map,
    solve_point,
    tilt_range_rad,
    write_moment_map,
)

IN_LOOP_PAD = PadGeometry(min_size_m=0.01, max_size_m=0.06, growth_rate=3.0)  # fem's mesh
GAPS_M = (0.0, 0.001, 0.002, 0.004)
CURRENTS_A = (0.0, 5.0, 10.0, 20.0)
DERIVATIVE_RTOL = 1e-6  # central differences of the interpolant against its derivatives
KERNEL_RTOL = 1e-10  # compiled kernel against the scipy splines
# Against direct solves at a map row (10 A, 1 mm), between the tilt nodes: W' is the solved
# one to 2e-7; the moment ∂W'/∂θ against the solve's Maxwell-stress moment within 0.13 %
# (pitch) and 0.53 % (roll), the size of the two force methods' difference at the nodes.
TILT_COENERGY_RTOL = 1e-6
TILT_MOMENT_RTOL = 0.01
# Beyond the tilt range (u = 1.5, the quadratic continuation of φ4): 2.3-2.5 % low.
CONTINUATION_MOMENT_RTOL = 0.04
# Between the coarse rows and columns of this map (7.5 A, 1.5 mm, u = 0.75): 5.0 % (pitch) and
# 1.4 % (roll), the (i, y) interpolation of the coarse grid.
GRID_MOMENT_RTOL = 0.07
# Pitch and roll together (full model; the map has no mixed term): 1.9 % (pitch) and 5.8 %
# (roll) low at u = 0.75 on both axes.
MIXED_MOMENT_RTOL = 0.08


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    pad = IN_LOOP_PAD
    cache = tmp_path_factory.mktemp("solves")
    fmap = compute_map(pad, TableGrid(GAPS_M, CURRENTS_A), progress=None, cache_dir=cache)
    mmap = compute_moment_map(pad, MomentGrid(GAPS_M, CURRENTS_A), progress=None,
                              cache_dir=cache)
    return pad, fmap, mmap


def _poses(pad: PadGeometry, rows: list[tuple[float, float, float]]) -> np.ndarray:
    """Poses (gap, u_pitch, u_roll) with the angles as fractions of the map's tilt range."""
    pose = np.zeros((len(rows), 6))
    for k, (y, up, ur) in enumerate(rows):
        pose[k, 1] = y
        pose[k, 5] = up * tilt_range_rad(pad, "pitch", air_gap_m(pad, y))[0]
        pose[k, 3] = ur * tilt_range_rad(pad, "roll", air_gap_m(pad, y))[0]
    return pose


def test_moments_force_and_flux_are_coenergy_derivatives(maps) -> None:
    """M = ∂W'/∂θ (pitch and roll), F = ∂W'/∂y, ψ = ∂W'/∂i, ∂ψ/∂θ = ∂M/∂i and ∂ψ/∂y = ∂F/∂i by
    central differences of the model's co-energy: inside the tilt range, beyond it (the
    continuation), below contact (penetration) and at negative current."""
    pad, fmap, mmap = maps
    model = FluxMapModel(5, pad, fmap=fmap, moments=mmap)
    # off the current knots, where the spline's third derivative jumps (a difference of ψ is
    # first-order there)
    i = np.array([7.5, 15.0, 6.0, -10.0, 12.0])
    pose = _poses(pad, [(0.0015, 0.5, 0.3), (0.0005, -1.3, 0.8), (-2e-6, 0.4, -0.6),
                        (0.003, 0.2, 1.6), (0.0002, 0.0, 0.0)])
    st = model.evaluate(i, pose)
    assert np.all(st.moment_Nm[:4, 2] * pose[:4, 5] > 0)  # tilting further: destabilising
    assert np.all(st.moment_Nm[:4, 0] * pose[:4, 3] > 0)
    np.testing.assert_array_equal(st.moment_Nm[4], 0.0)  # untilted: no moment

    def coenergy(i_, pose_):
        return model.evaluate(i_, pose_).coenergy_J

    for axis, (k, m, _) in TILT_AXES.items():
        h = 1e-4 * np.abs(pose[:, k]).max()
        up, dn = pose.copy(), pose.copy()
        up[:, k] += h
        dn[:, k] -= h
        fd = (coenergy(i, up) - coenergy(i, dn)) / (2 * h)
        np.testing.assert_allclose(st.moment_Nm[:, m], fd, rtol=DERIVATIVE_RTOL, atol=1e-9,
                                   err_msg=axis)
        fd_i = (model.evaluate(i, up).flux_linkage_Wb - model.evaluate(i, dn).flux_linkage_Wb)
        np.testing.assert_allclose(st.dflux_dpose[:, k], fd_i / (2 * h), rtol=DERIVATIVE_RTOL,
                                   atol=1e-12, err_msg=axis)
    h_y = 1e-8
    up, dn = pose.copy(), pose.copy()
    up[:, 1] += h_y
    dn[:, 1] -= h_y
    np.testing.assert_allclose(st.force_N[:, 1], (coenergy(i, up) - coenergy(i, dn)) / (2 * h_y),
                               rtol=DERIVATIVE_RTOL)
    h_i = 1e-4
    fd_psi = (coenergy(i + h_i, pose) - coenergy(i - h_i, pose)) / (2 * h_i)
    np.testing.assert_allclose(st.flux_linkage_Wb, fd_psi, rtol=DERIVATIVE_RTOL)
    # reciprocity: ∂ψ/∂θ = ∂M/∂i, ∂ψ/∂y = ∂F/∂i
    up_i, dn_i = model.evaluate(i + h_i, pose), model.evaluate(i - h_i, pose)
    dgen = (up_i.generalized_force - dn_i.generalized_force) / (2 * h_i)
    for k in (1, 3, 5):
        np.testing.assert_allclose(st.dflux_dpose[:, k], dgen[:, k], rtol=DERIVATIVE_RTOL,
                                   atol=1e-12)
    np.testing.assert_allclose((up_i.flux_linkage_Wb - dn_i.flux_linkage_Wb) / (2 * h_i),
                               st.incremental_inductance_H, rtol=DERIVATIVE_RTOL)
    np.testing.assert_allclose(st.energy_J + st.coenergy_J, i * st.flux_linkage_Wb,
                               rtol=1e-12)


def test_compiled_kernel_is_the_reference_and_zero_tilt_the_flux_map(maps) -> None:
    pad, fmap, mmap = maps
    with_moments = FluxMapModel(4, pad, fmap=fmap, moments=mmap)
    i = np.array([7.5, 15.0, 5.0, 25.0])
    pose = _poses(pad, [(0.0015, 0.5, 0.3), (0.0005, -1.3, 0.8), (-2e-6, 0.4, -0.6),
                        (0.01, 0.0, 0.0)])
    fast, ref = with_moments.evaluate(i, pose), with_moments.evaluate_reference(i, pose)
    for name in ("flux_linkage_Wb", "incremental_inductance_H", "dflux_dpose", "force_N",
                 "moment_Nm", "energy_J", "coenergy_J"):
        np.testing.assert_allclose(getattr(fast, name), getattr(ref, name), rtol=KERNEL_RTOL,
                                   atol=1e-12, err_msg=name)
    untilted = pose.copy()
    untilted[:, 3:] = 0.0
    plain = FluxMapModel(4, pad, fmap=fmap).evaluate(i, untilted)
    tilt0 = with_moments.evaluate(i, untilted)
    for name in ("flux_linkage_Wb", "force_N", "coenergy_J", "dflux_dpose"):
        np.testing.assert_allclose(getattr(tilt0, name), getattr(plain, name), rtol=1e-12,
                                   atol=1e-12, err_msg=name)
    assert with_moments.describe()["moments"] == mmap.meta["key"]


def test_moment_map_files_round_trip(maps, tmp_path) -> None:
    _, _, mmap = maps
    write_moment_map(mmap, tmp_path)
    again = MomentMap.load(tmp_path / "moment_map.npz")
    for name in MomentMap._ARRAYS:
        np.testing.assert_array_equal(getattr(again, name), getattr(mmap, name))
    assert again.meta == mmap.meta
    rows = np.loadtxt(tmp_path / "moment_map.csv", delimiter=",", skiprows=1)
    assert rows.shape == (mmap.coenergy_J.size, 8)
    np.testing.assert_array_equal(rows[:, 7], mmap.coenergy_J.ravel())


def _direct(pad, axis, y, i, u):
    theta = u * tilt_range_rad(pad, axis, air_gap_m(pad, y))[0]
    return theta, solve_point(pad, SolvePoint(y, i, axis, theta))


@pytest.mark.parametrize("axis", list(TILT_AXES))
def test_moment_map_matches_direct_solves_between_its_nodes(maps, axis) -> None:
    """Between the tilt nodes at a map row, beyond the tilt range, and between the rows and
    columns of the coarse grid: the model's W' and M against the complete model's."""
    pad, fmap, mmap = maps
    model = FluxMapModel(1, pad, fmap=fmap, moments=mmap)
    k, m = TILT_AXES[axis][:2]
    for y, i, u, rtol_m, rtol_w in ((0.001, 10.0, 0.25, TILT_MOMENT_RTOL, TILT_COENERGY_RTOL),
                                    (0.001, 10.0, 0.75, TILT_MOMENT_RTOL, TILT_COENERGY_RTOL),
                                    (0.001, 10.0, 1.5, CONTINUATION_MOMENT_RTOL, None),
                                    (0.0015, 7.5, 0.75, GRID_MOMENT_RTOL, None)):
        theta, fem = _direct(pad, axis, y, i, u)
        pose = np.zeros((1, 6))
        pose[0, 1], pose[0, k] = y, theta
        st = model.evaluate([i], pose)
        where = f"{axis} {u} of the range at {y * 1e3} mm, {i} A"
        assert st.moment_Nm[0, m] == pytest.approx(fem["moment_Nm"], rel=rtol_m), where
        if rtol_w is not None:
            assert st.coenergy_J[0] == pytest.approx(fem["coenergy_J"], rel=rtol_w), where


def test_pitch_and_roll_together_against_the_full_model(maps) -> None:
    """The map's tilt nodes lie on the axes (no mixed pitch-roll term): both moments against
    a direct solve of the full model tilted about both axes."""
    pad, fmap, mmap = maps
    model = FluxMapModel(1, pad, fmap=fmap, moments=mmap)
    y, i = 0.001, 10.0
    pose = _poses(pad, [(y, 0.75, 0.75)])
    full = pad.replace(symmetry="full")
    prob = MagnetostaticProblem(pad_geometry(full, air_gap_m(pad, y)), full.mesh_controls())
    rel = pose[0].copy()
    rel[1] = 0.0
    sol = prob.moved("pad", rel).solve({"winding": i})
    fem = maxwell_force(sol, "pad").moment_Nm
    st = model.evaluate([i], pose)
    np.testing.assert_allclose(st.moment_Nm[0, [0, 2]], fem[[0, 2]], rtol=MIXED_MOMENT_RTOL)


def test_the_rig_model_takes_the_pads_moment_map_from_the_cache(tmp_path, monkeypatch) -> None:
    """``flux_map`` built from a rig configuration uses the moment map cached (or shipped)
    under its pad's key, and none (no moments) without one: it is never computed there (the
    shipped map hidden here)."""
    from magbrake_sim.config import load_config
    from magbrake_sim.em.registry import create_model
    from magbrake_sim.fem import tables
    from magbrake_sim.fem.io import pad_from_config

    monkeypatch.setenv("MAGBRAKE_CACHE", str(tmp_path))
    monkeypatch.setattr(tables, "shipped_moment_path", lambda key: tmp_path / "not shipped")
    cfg = load_config(None).with_changes(**{"pads.count": 1})
    pose = np.array([[0.0, 0.001, 0.0, 2e-4, 0.0, 2e-4]])
    assert create_model("flux_map", cfg).moments is None
    assert np.all(create_model("flux_map", cfg).evaluate([10.0], pose).moment_Nm == 0.0)
    pad = pad_from_config(cfg)
    grid = tables.DEFAULT_MOMENT_GRID
    i, y = np.array(grid.currents_A), np.array(grid.gaps_m)
    f = np.array([0.0, *grid.fractions])
    # a made-up map: W' grows with the tilt as 1e-3 J u² (i / 1 A)² on both axes
    coenergy = np.broadcast_to(1e-3 * (i[:, None, None] * f[None, None, :]) ** 2,
                               (2, i.size, y.size, f.size)).copy()
    angles = np.array([[[u * tilt_range_rad(pad, axis, air_gap_m(pad, g))[0] for u in f]
                        for g in y] for axis in TILT_AXES])
    zeros = np.zeros_like(coenergy)
    meta = {"pad": pad.to_dict(), "key": tables.moment_key(pad, grid), "tilt_fraction":
            tables.TILT_FRACTION, "tilt_cap_rad": tables.TILT_CAP_RAD,
            "tilt_radius_m": [tables._tilt_radius_m(pad, axis) for axis in TILT_AXES]}
    (tmp_path / "fem").mkdir()
    MomentMap(i, y, f, angles, coenergy, zeros, zeros, zeros, meta).save(
        tmp_path / "fem" / f"moment_map_{meta['key']}.npz")
    model = create_model("flux_map", cfg)
    assert model.moments is not None and model.describe()["moments"] == meta["key"]
    moment = model.evaluate([10.0], pose).moment_Nm[0]
    assert moment[0] > 0 and moment[2] > 0 and moment[1] == 0


# The shipped moment map against direct solves on its own mesh between its rows and columns
# (7 A between 4 and 10 A, 0.5 mm between 0.3 and 1 mm, 0.6 of the tilt range): 2.0 % (pitch)
# and 0.7 % (roll) high
SHIPPED_MOMENT_RTOL = 0.04


@pytest.mark.parametrize("axis", list(TILT_AXES))
def test_the_default_rig_ships_its_moment_map(axis) -> None:
    """The default pad's moment map ships with the package (key of the pad and the default
    moment grid), so the default model has pitch and roll moments from the start; between its
    nodes it follows the complete model."""
    from magbrake_sim.config import load_config
    from magbrake_sim.em.registry import create_model
    from magbrake_sim.fem.io import pad_from_config
    from magbrake_sim.fem.tables import DEFAULT_MOMENT_GRID, moment_key, shipped_moment_path

    cfg = load_config(None).with_changes(**{"pads.count": 1})
    pad = pad_from_config(cfg)
    key = moment_key(pad, DEFAULT_MOMENT_GRID)
    assert shipped_moment_path(key).is_file(), f"no shipped moment map for the default pad ({key})"
    model = create_model("flux_map", cfg)
    assert model.describe()["moments"] == key
    y, i, u = 0.0005, 7.0, 0.6
    k, m = TILT_AXES[axis][:2]
    theta, fem = _direct(pad, axis, y, i, u)
    pose = np.zeros((1, 6))
    pose[0, 1], pose[0, k] = y, theta
    got = model.evaluate([i], pose).moment_Nm[0, m]
    assert got == pytest.approx(fem["moment_Nm"], rel=SHIPPED_MOMENT_RTOL), \
        f"{axis}: map {got:.4g} N m, FEM {fem['moment_Nm']:.4g} N m"
