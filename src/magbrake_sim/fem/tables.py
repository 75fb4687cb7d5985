"""Tables for the lumped and flux-map models, extracted from the complete model.

* ``L(y)`` the way Section 3.2.2 prescribes: for each gap, solve, take the coil's flux
  linkage Φ and L = Φ / i at the reference current.
* Eq 15 fit: L(y) = μ N² A_g / (l + y2 (y/y2)^α), with μ N² A_g = L(0) l; α and l are fitted
  in log space; the RMS relative residual is reported.
* Flux map ψ(i, y), force map F_y(i, y) (Maxwell stress) and co-energy W'(i, y) on a grid.
* Moment map: the co-energy (and ψ, F_y, the Maxwell-stress moment) with the pad tilted in
  pitch (γ, about z) or in roll (α, about x) on the nodes of each tilt axis through zero tilt,
  for the pitch and roll moments of the ``flux_map`` model (see :class:`MomentMap`).

Every point of a map is one nonlinear solve from zero field (:func:`solve_point`), so its
result does not depend on which solves ran before it nor on where: :func:`run_solves` runs
them in this process, on a local process pool (``jobs``) or on a Dask cluster
(``scheduler``), caches each finished solve on disk (written atomically) and, restarted
after an interruption, solves only the points not cached yet.

Files written to the output directory:
``inductance_table.csv`` (``gap_m,inductance_H``), ``flux_force_map.npz`` (arrays
``current_A`` (ni,), ``gap_m`` (ny,), ``flux_linkage_Wb``, ``force_y_N``, ``coenergy_J``,
``incremental_inductance_H`` (ni, ny) and ``meta`` (JSON text)), ``flux_force_map.csv`` (one
row per point: ``current_A,gap_m,flux_linkage_Wb,force_y_N,coenergy_J``) and
``alpha_fit.json``; with moments ``moment_map.npz`` (:meth:`MomentMap.save`) and
``moment_map.csv`` (``axis,current_A,gap_m,angle_rad,flux_linkage_Wb,force_y_N,moment_Nm,
coenergy_J``). Results are cached by a hash of geometry, materials, mesh controls and grids.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, TypeVar

import numpy as np
from scipy.optimize import least_squares

from ..errors import ConfigError, ModelError
from .geometry import SymmetryPlane
from .pad import PadGeometry, air_gap_m, pad_geometry
from .post import maxwell_force
from .problem import MagnetostaticProblem

__all__ = ["TableGrid", "MomentGrid", "FluxForceMap", "MomentMap", "SolvePoint", "solve_point",
           "run_solves", "compute_map", "compute_moment_map", "fit_alpha", "write_tables",
           "write_moment_map", "table_key", "moment_key", "cached_map", "cached_moment_map",
           "tilt_range_rad", "DEFAULT_GRID", "DEFAULT_MOMENT_GRID", "TILT_AXES"]

_FORMAT_VERSION = 2  # bump when the engine changes results (2: gaps above the residual air gap)
Y2_M = 0.35  # Section 4: the gap where the field is dispersed in air
# The tilt range of the moment maps at air gap g: θ_max = cap · tanh(f g / (2 R cap)), R the
# enclosure's farthest edge from the tilt axis. The rotation is a mesh deformation whose
# stretched cells are the lower half of the air gap under the enclosure (motion.py), so an
# edge of the enclosure moves by at most f of that half gap; the cap keeps large gaps at
# small-angle tilts (the mechanics' small-rotation kinematics).
TILT_FRACTION = 0.5
TILT_CAP_RAD = 0.02
# axis name -> (pose index, moment index, symmetry plane the tilt keeps: pitch about z keeps
# z = 0, roll about x keeps x = 0)
TILT_AXES = {"pitch": (5, 2, 2), "roll": (3, 0, 0)}
_SCHEDULER_TIMEOUT_S = 30  # connecting to a Dask scheduler


@dataclass(frozen=True)
class TableGrid:
    gaps_m: tuple[float, ...]
    currents_A: tuple[float, ...]
    reference_current_A: float = 5.0  # i for L = Φ / i (about the rig's steady current)


@dataclass(frozen=True)
class MomentGrid:
    """The moment map's nodes: gaps and currents as a :class:`TableGrid`'s, and the tilt nodes
    of each axis as fractions of its range :func:`tilt_range_rad` (zero tilt is always a
    node; the co-energy between is even in the angle, quadratic plus quartic)."""

    gaps_m: tuple[float, ...]
    currents_A: tuple[float, ...]
    fractions: tuple[float, float] = (0.5, 1.0)

    def __post_init__(self) -> None:
        f = tuple(float(v) for v in self.fractions)
        if len(f) != 2 or not 0.0 < f[0] < f[1] == 1.0:
            raise ConfigError(f"moment grid: expected two tilt fractions 0 < f1 < f2 = 1, "
                              f"found {self.fractions}")


# Gaps are the mechanics' (0 = contact; the air gap adds the pad's residual contact_gap_m),
# dense below 1 mm where the force falls fastest (a cubic in log(y + y_s) between 0 and
# 0.5 mm alone missed the FEM force there by up to 50 %).
DEFAULT_GRID = TableGrid(
    gaps_m=(0.0, 0.0001, 0.0002, 0.0003, 0.0005, 0.0007, 0.001, 0.0015, 0.002, 0.003, 0.004,
            0.007, 0.012, 0.02, 0.035, 0.06, 0.1, 0.17, 0.35),
    currents_A=(0.0, 1.0, 2.5, 5.0, 7.5, 10.0, 15.0, 25.0, 40.0, 70.0, 100.0))
# The moment map's nodes: coarser than the flux map's (its solves are half models), with the
# same ends, which the model needs; the tilt terms are interpolated between them
DEFAULT_MOMENT_GRID = MomentGrid(
    gaps_m=(0.0, 0.0003, 0.001, 0.003, 0.012, 0.05, 0.35),
    currents_A=(0.0, 4.0, 10.0, 25.0, 100.0))


def tilt_range_rad(pad: PadGeometry, axis: str, air_gap_m: float) -> tuple[float, float]:
    """θ_max [rad] of the moment map's tilt ``axis`` at the air gap [m] and dθ_max/dg [rad/m]."""
    R = _tilt_radius_m(pad, axis)
    t = np.tanh(TILT_FRACTION * air_gap_m / (2.0 * R * TILT_CAP_RAD))
    return float(TILT_CAP_RAD * t), float(TILT_FRACTION / (2.0 * R) * (1.0 - t * t))


def _tilt_radius_m(pad: PadGeometry, axis: str) -> float:
    """The distance of the pad enclosure's farthest edge from the tilt axis (x for pitch, z
    for roll)."""
    geo = pad_geometry(pad, pad.contact_gap_m)
    lo, hi = geo.enclosure(geo.bodies[0])
    a = 0 if axis == "pitch" else 2
    return float(max(abs(lo[a]), abs(hi[a])))


@dataclass
class FluxForceMap:
    current_A: np.ndarray
    gap_m: np.ndarray
    flux_linkage_Wb: np.ndarray
    force_y_N: np.ndarray
    coenergy_J: np.ndarray
    incremental_inductance_H: np.ndarray
    meta: dict

    def inductance_table(self, reference_current_A: float) -> tuple[np.ndarray, np.ndarray]:
        k = int(np.argmin(np.abs(self.current_A - reference_current_A)))
        return self.gap_m, self.flux_linkage_Wb[k] / self.current_A[k]

    def save(self, path: Path) -> None:
        np.savez_compressed(path, current_A=self.current_A, gap_m=self.gap_m,
                            flux_linkage_Wb=self.flux_linkage_Wb, force_y_N=self.force_y_N,
                            coenergy_J=self.coenergy_J,
                            incremental_inductance_H=self.incremental_inductance_H,
                            meta=json.dumps(self.meta))

    @classmethod
    def load(cls, path: Path) -> "FluxForceMap":
        with np.load(path) as d:
            return cls(d["current_A"], d["gap_m"], d["flux_linkage_Wb"], d["force_y_N"],
                       d["coenergy_J"], d["incremental_inductance_H"], json.loads(str(d["meta"])))


@dataclass
class MomentMap:
    """The pad tilted about its face centre on the nodes of each axis (pitch, roll) through
    zero tilt: arrays (2, ni, ny, 3), axis 0 pitch and 1 roll, last index the tilt node
    (0, f1, 1) × :func:`tilt_range_rad` at the row's air gap (``angle_rad``). ``moment_Nm`` is
    the Maxwell-stress moment about the tilt axis (a check of ∂W'/∂θ; the model takes the
    co-energy only). The tilt nodes lie on the two axes, not on a tensor grid: the model's
    co-energy is the sum of the two axes' changes (no mixed pitch-roll term)."""

    current_A: np.ndarray
    gap_m: np.ndarray
    fractions: np.ndarray  # (3,): 0, f1, 1
    angle_rad: np.ndarray  # (2, ny, 3)
    coenergy_J: np.ndarray
    flux_linkage_Wb: np.ndarray
    force_y_N: np.ndarray
    moment_Nm: np.ndarray
    meta: dict

    _ARRAYS: ClassVar[tuple[str, ...]] = ("current_A", "gap_m", "fractions", "angle_rad",
                                          "coenergy_J", "flux_linkage_Wb", "force_y_N",
                                          "moment_Nm")

    def save(self, path: Path) -> None:
        np.savez_compressed(path, **{n: getattr(self, n) for n in self._ARRAYS},
                            meta=json.dumps(self.meta))

    @classmethod
    def load(cls, path: Path) -> "MomentMap":
        with np.load(path) as d:
            return cls(**{n: d[n] for n in cls._ARRAYS}, meta=json.loads(str(d["meta"])))


def _pad_blob(pad: PadGeometry) -> list:
    """What identifies a pad's solves: format version, pad values, materials (B-H data)."""
    geo = pad_geometry(pad, 0.001)
    return [_FORMAT_VERSION, pad.to_dict(), [repr(m.key()) for m in geo.materials.values()]]


def _hash(blob: Any) -> str:
    return hashlib.sha256(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()[:16]


def table_key(pad: PadGeometry, grid: TableGrid) -> str:
    """Hash of everything that changes the tables: geometry, materials (B-H data), mesh
    controls, grids and the engine's format version."""
    return _hash(_pad_blob(pad) + [list(grid.gaps_m), list(grid.currents_A),
                                   grid.reference_current_A])


def moment_key(pad: PadGeometry, grid: MomentGrid) -> str:
    """:func:`table_key` of a moment map (its grid and tilt range included)."""
    return _hash(_pad_blob(pad) + ["moments", list(grid.gaps_m), list(grid.currents_A),
                                   list(grid.fractions), TILT_FRACTION, TILT_CAP_RAD])


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# --- one solve, and many of them ---------------------------------------------------------
class SolvePoint(NamedTuple):
    """One solve of a map: the mechanics' gap [m], the current [A] and the tilt (axis
    ``"none"``, ``"pitch"`` or ``"roll"``, angle [rad]) of the pad about its face centre."""

    gap_m: float
    current_A: float
    axis: str = "none"
    angle_rad: float = 0.0

    def label(self) -> str:
        tilt = "" if self.axis == "none" else f", {self.axis} {self.angle_rad * 1e3:.4g} mrad"
        return f"gap {self.gap_m * 1e3:.2f} mm, {self.current_A:.1f} A{tilt}"


_LAST = threading.local()  # this thread's last problem (see _problem)


def _problem(pad: PadGeometry, point: SolvePoint) -> MagnetostaticProblem:
    """The point's problem: the quarter model untilted, else the half keeping the symmetry
    plane the tilt keeps, moved by mesh deformation. Each thread keeps its last one for its
    next point of the same pad and pose (a problem holds no state between solves from zero
    field: the result is the same as on a new one)."""
    key = (_hash(_pad_blob(pad)), point.gap_m, point.axis, point.angle_rad)
    last = getattr(_LAST, "problem", None)
    if last is not None and last[0] == key:
        return last[1]
    geo = pad_geometry(pad, air_gap_m(pad, point.gap_m))
    if point.axis != "none":
        if point.axis not in TILT_AXES:
            raise ModelError(f"tilt axis {point.axis!r}: expected none, pitch or roll")
        pose_index, _, plane = TILT_AXES[point.axis]
        geo = dataclasses.replace(geo, symmetry=[SymmetryPlane(plane)])
    prob = MagnetostaticProblem(geo, pad.mesh_controls())
    if point.axis != "none" and point.angle_rad != 0.0:
        pose = np.zeros(6)
        pose[pose_index] = point.angle_rad
        prob = prob.moved("pad", pose)
    _LAST.problem = (key, prob)
    return prob


def solve_point(pad: PadGeometry, point: SolvePoint) -> dict[str, float]:
    """One map point solved from zero field: ψ [Wb], F_y [N] and the moment about the tilt
    axis [N m] (Maxwell stress), W' [J], L_inc [H], Newton iterations and DOFs."""
    prob = _problem(pad, point)
    sol = prob.solve({"winding": float(point.current_A)})
    mst = maxwell_force(sol, "pad")
    moment = 0.0 if point.axis == "none" else float(mst.moment_Nm[TILT_AXES[point.axis][1]])
    return {"flux_linkage_Wb": sol.flux_linkage_Wb("winding"),
            "force_y_N": float(mst.force_N[1]), "moment_Nm": moment,
            "coenergy_J": sol.coenergy_J(),
            "incremental_inductance_H": sol.incremental_inductance_H()["winding"]["winding"],
            "newton_iterations": int(sol.newton.iterations), "dofs": int(prob.dofs)}


def _point_file(cache_dir: Path, pad_hash: str, point: SolvePoint) -> Path:
    return cache_dir / f"solves_{pad_hash}" / f"{_hash([*point])}.json"


def _read_point(path: Path, point: SolvePoint) -> dict[str, float] | None:
    """The cached solve of ``point``, or None if absent, unreadable or another point's (then
    it is solved again)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.pop("point", None) != list(point) \
            or "coenergy_J" not in data:
        return None
    return data


def _write_point(path: Path, point: SolvePoint, result: dict[str, float]) -> None:
    """Write atomically (a temporary file in the same directory, then renamed): an
    interrupted run leaves either the whole file or none."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump({"point": list(point), **result}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def run_solves(pad: PadGeometry, points: Sequence[SolvePoint], *, jobs: int = 1,
               scheduler: str | None = None, cache_dir: Path | None = None,
               progress: Callable[[str], None] | None = _progress) -> list[dict[str, float]]:
    """Results of :func:`solve_point` for every point, in the order given: from the cache
    directory where a solve is cached, else solved here (``jobs`` = 1), on a local pool of
    ``jobs`` processes, or on the Dask cluster whose scheduler is at ``scheduler``; each
    finished solve is cached at once. The results do not depend on the engine or ``jobs``."""
    if jobs < 1:
        raise ConfigError(f"jobs: expected at least 1 worker, found {jobs}")
    pad_hash = _hash(_pad_blob(pad))
    results: list[dict[str, float] | None] = [None] * len(points)
    todo: list[int] = []
    for k, p in enumerate(points):
        results[k] = _read_point(_point_file(cache_dir, pad_hash, p), p) if cache_dir else None
        if results[k] is None:
            todo.append(k)
    total, t0 = len(points), time.perf_counter()
    if progress and cache_dir is not None and len(todo) < total:
        progress(f"fem table: {total - len(todo)} of {total} solves from the cache "
                 f"{cache_dir / f'solves_{pad_hash}'}")

    def finished(k: int, result: dict[str, float]) -> None:
        results[k] = result
        if cache_dir is not None:
            _write_point(_point_file(cache_dir, pad_hash, points[k]), points[k], result)
        if progress:
            done = total - sum(r is None for r in results)
            elapsed = time.perf_counter() - t0
            left = sum(r is None for r in results)
            per_solve = elapsed / max(done - (total - len(todo)), 1)  # wall time, all workers
            progress(f"fem table: [{done}/{total}] {points[k].label()}: psi "
                     f"{result['flux_linkage_Wb']:.4f} Wb, F_y {result['force_y_N']:.1f} N, "
                     f"M {result['moment_Nm']:.3g} N m ({elapsed:.0f} s, about "
                     f"{per_solve * left:.0f} s left, {result['dofs']} DOFs)")

    if scheduler:
        _run_dask(pad, points, todo, scheduler, finished)
    elif jobs == 1 or len(todo) <= 1:
        for k in todo:
            finished(k, solve_point(pad, points[k]))
    else:
        _run_pool(pad, points, todo, jobs, finished)
    return [r for r in results if r is not None]


def _run_pool(pad, points, todo, jobs, finished) -> None:
    # spawn: a fresh interpreter per worker (no forked copies of this process's threads)
    with ProcessPoolExecutor(max_workers=min(jobs, len(todo)),
                             mp_context=get_context("spawn")) as pool:
        pending = {pool.submit(solve_point, pad, points[k]): k for k in todo}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    finished(pending.pop(fut), fut.result())
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise


def _run_dask(pad, points, todo, scheduler, finished) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed (pip install distributed, "
                          "pinned in requirements.txt)") from None
    try:
        client = Client(scheduler, timeout=_SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler "
                          f"({exc})") from None
    with client:
        futures = {client.submit(solve_point, pad, points[k], pure=False): k for k in todo}
        try:
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
        except BaseException:
            client.cancel(list(futures))
            raise


# --- the maps ----------------------------------------------------------------------------
def _currents(grid: TableGrid) -> np.ndarray:
    return np.asarray(sorted(set(grid.currents_A) | {grid.reference_current_A}), float)


def compute_map(pad: PadGeometry, grid: TableGrid = DEFAULT_GRID,
                progress: Callable[[str], None] | None = _progress, *, jobs: int = 1,
                scheduler: str | None = None, cache_dir: Path | None = None) -> FluxForceMap:
    """Solve every (i, y) of the grid (see :func:`run_solves` for ``jobs``, ``scheduler``
    and ``cache_dir``)."""
    currents, gaps = _currents(grid), np.asarray(grid.gaps_m, float)
    points = [SolvePoint(float(y), float(i)) for y in gaps for i in currents]
    t0 = time.perf_counter()
    res = run_solves(pad, points, jobs=jobs, scheduler=scheduler, cache_dir=cache_dir,
                     progress=progress)

    def table(name: str) -> np.ndarray:
        return np.array([r[name] for r in res]).reshape(len(gaps), len(currents)).T.copy()

    meta = {"pad": pad.to_dict(), "key": table_key(pad, grid),
            "reference_current_A": grid.reference_current_A,
            "newton_iterations": int(sum(r["newton_iterations"] for r in res)),
            "dofs_last": int(res[-1]["dofs"]),
            "force": "Maxwell stress on the pad's enclosure", "sign": "attracting F_y < 0"}
    if progress:
        progress(f"fem table: flux map of {len(points)} points in "
                 f"{time.perf_counter() - t0:.0f} s")
    return FluxForceMap(currents, gaps, table("flux_linkage_Wb"), table("force_y_N"),
                        table("coenergy_J"), table("incremental_inductance_H"), meta)


def compute_moment_map(pad: PadGeometry, grid: MomentGrid = DEFAULT_MOMENT_GRID,
                       progress: Callable[[str], None] | None = _progress, *, jobs: int = 1,
                       scheduler: str | None = None, cache_dir: Path | None = None
                       ) -> MomentMap:
    """Solve every (i, y) of the grid untilted (quarter model) and at each tilt node of
    pitch and roll (half models), see :class:`MomentMap`."""
    currents = np.asarray(sorted(set(grid.currents_A)), float)
    gaps = np.asarray(grid.gaps_m, float)
    fractions = np.array([0.0, *grid.fractions])
    angles = np.array([[[f * tilt_range_rad(pad, axis, air_gap_m(pad, y))[0] for f in fractions]
                        for y in gaps] for axis in TILT_AXES])
    points = [SolvePoint(float(y), float(i)) for y in gaps for i in currents]
    for a, axis in enumerate(TILT_AXES):
        points += [SolvePoint(float(y), float(i), axis, float(angles[a, j, n]))
                   for j, y in enumerate(gaps) for n in (1, 2) for i in currents]
    t0 = time.perf_counter()
    res = run_solves(pad, points, jobs=jobs, scheduler=scheduler, cache_dir=cache_dir,
                     progress=progress)
    ni, ny = len(currents), len(gaps)
    shape = (2, ni, ny, 3)
    out = {n: np.zeros(shape) for n in ("coenergy_J", "flux_linkage_Wb", "force_y_N",
                                        "moment_Nm")}
    flat = iter(res)
    for j in range(ny):
        for k in range(ni):
            r = next(flat)
            for name, arr in out.items():
                arr[:, k, j, 0] = r[name]
    for a in range(2):
        for j in range(ny):
            for n in (1, 2):
                for k in range(ni):
                    r = next(flat)
                    for name, arr in out.items():
                        arr[a, k, j, n] = r[name]
    meta = {"pad": pad.to_dict(), "key": moment_key(pad, grid), "axes": list(TILT_AXES),
            "tilt_fraction": TILT_FRACTION, "tilt_cap_rad": TILT_CAP_RAD,
            "tilt_radius_m": [_tilt_radius_m(pad, axis) for axis in TILT_AXES],
            "newton_iterations": int(sum(r["newton_iterations"] for r in res)),
            "solves": len(points),
            "moment": "Maxwell stress on the pad's enclosure about the face centre"}
    if progress:
        progress(f"fem table: moment map of {len(points)} points in "
                 f"{time.perf_counter() - t0:.0f} s")
    return MomentMap(currents, gaps, fractions, angles, out["coenergy_J"],
                     out["flux_linkage_Wb"], out["force_y_N"], out["moment_Nm"], meta)


def fit_alpha(gap_m: np.ndarray, inductance_H: np.ndarray, y2_m: float = Y2_M) -> dict:
    """Eq 15 with μ N² A_g = L(0) l: fit α and l to log L; return them and the residual."""
    y, L = np.asarray(gap_m, float), np.asarray(inductance_H, float)
    L0 = float(L[np.argmin(y)])

    def model(x):
        alpha, log_l = x
        return L0 * np.exp(log_l) / (np.exp(log_l) + y2_m * (y / y2_m) ** alpha)

    res = least_squares(lambda x: np.log(model(x)) - np.log(L), x0=[1.5, np.log(0.01)],
                        bounds=([0.2, np.log(1e-6)], [10.0, np.log(10.0)]))
    rel = model(res.x) / L - 1
    out: dict[str, Any] = {
        "alpha": float(res.x[0]), "l_m": float(np.exp(res.x[1])), "L0_H": L0,
        "mu_N2_Ag_H_m": L0 * float(np.exp(res.x[1])), "y2_m": y2_m,
        "rms_relative_residual": float(np.sqrt(np.mean(rel ** 2))),
        "max_relative_residual": float(np.max(np.abs(rel)))}
    # Eq 15 plus a gap-independent leakage inductance (the winding's flux that does not
    # cross the gap), L = L_leak + (L0 - L_leak) l / (l + y2 (y/y2)^α): Eq 15 alone has no
    # floor, the FEM L(y) has one.
    L_inf = float(L[np.argmax(y)])

    def model_leak(x):
        alpha, log_l, frac = x
        leak = frac * L_inf
        l_ = np.exp(log_l)
        return leak + (L0 - leak) * l_ / (l_ + y2_m * (y / y2_m) ** alpha)

    res2 = least_squares(lambda x: np.log(model_leak(x)) - np.log(L),
                         x0=[1.0, np.log(0.01), 0.9], bounds=([0.2, np.log(1e-6), 0.0],
                                                              [10.0, np.log(10.0), 1.0]))
    rel2 = model_leak(res2.x) / L - 1
    out["with_leakage"] = {"alpha": float(res2.x[0]), "l_m": float(np.exp(res2.x[1])),
                           "leakage_inductance_H": float(res2.x[2] * L_inf),
                           "rms_relative_residual": float(np.sqrt(np.mean(rel2 ** 2))),
                           "max_relative_residual": float(np.max(np.abs(rel2)))}
    return out


def _cache_dir() -> Path:
    return Path(os.environ.get("MAGBRAKE_CACHE", Path.home() / ".cache" / "magbrake")) / "fem"


def _writable_cache(progress: Callable[[str], None] | None) -> Path | None:
    """The user cache directory, or None if it cannot be created (a read-only home must not
    stop the computation; the solves are then not cached)."""
    cache = _cache_dir()
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        if progress:
            progress(f"fem table: cannot create the cache {cache} ({exc}); solves not cached")
        return None
    return cache


_DATA_DIR = Path(__file__).resolve().parent.parent / "data"
_Table = TypeVar("_Table", FluxForceMap, MomentMap)


def shipped_path(key: str) -> Path:
    return _DATA_DIR / f"fem_flux_map_{key}.npz"


def shipped_moment_path(key: str) -> Path:
    return _DATA_DIR / f"fem_moment_map_{key}.npz"


def _shipped_or_cached(shipped: Path, cached_name: str, cls: type[_Table],
                       compute: Callable[[Path | None], _Table] | None,
                       progress: Callable[[str], None] | None) -> _Table | None:
    """The table from the shipped data or the user cache (``cached_name`` in it), else
    ``compute(cache_dir)`` saved to the cache (None without ``compute``)."""
    for path in (shipped, _cache_dir() / cached_name):
        if path.is_file():
            if progress:
                progress(f"fem table: using cached {path}")
            return cls.load(path)
    if compute is None:
        return None
    cache = _writable_cache(progress)
    table = compute(cache)
    if cache is not None:
        _save_atomically(table, cache / cached_name)
    return table


def cached_map(pad: PadGeometry, grid: TableGrid = DEFAULT_GRID,
               progress: Callable[[str], None] | None = _progress, *, jobs: int = 1,
               scheduler: str | None = None) -> FluxForceMap:
    """The map from the shipped data or the user cache, computed (and cached, solve by solve
    and as a whole) otherwise."""
    key = table_key(pad, grid)
    fmap = _shipped_or_cached(
        shipped_path(key), f"flux_map_{key}.npz", FluxForceMap,
        lambda cache: compute_map(pad, grid, progress, jobs=jobs, scheduler=scheduler,
                                  cache_dir=cache), progress)
    assert fmap is not None  # computed when not found
    return fmap


def cached_moment_map(pad: PadGeometry, grid: MomentGrid = DEFAULT_MOMENT_GRID,
                      progress: Callable[[str], None] | None = _progress, *,
                      compute: bool = True, jobs: int = 1, scheduler: str | None = None
                      ) -> MomentMap | None:
    """:func:`cached_map` for the moment map; with ``compute=False`` None when neither shipped
    nor cached."""
    def computed(cache: Path | None) -> MomentMap:
        return compute_moment_map(pad, grid, progress, jobs=jobs, scheduler=scheduler,
                                  cache_dir=cache)
    key = moment_key(pad, grid)
    return _shipped_or_cached(shipped_moment_path(key), f"moment_map_{key}.npz", MomentMap,
                              computed if compute else None, progress)


def _save_atomically(table: FluxForceMap | MomentMap, path: Path) -> None:
    """``table.save`` to a temporary name in the same directory, then renamed."""
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npz")
    try:
        table.save(tmp)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # a full or read-only cache must not stop the run


def write_tables(fmap: FluxForceMap, out_dir: Path, reference_current_A: float) -> dict:
    out_dir.mkdir(parents=True, exist_ok=True)
    gaps, L = fmap.inductance_table(reference_current_A)
    np.savetxt(out_dir / "inductance_table.csv", np.column_stack([gaps, L]), delimiter=",",
               header="gap_m,inductance_H", comments="", fmt="%.9g")
    fit = fit_alpha(gaps, L)
    (out_dir / "alpha_fit.json").write_text(json.dumps(fit, indent=2) + "\n")
    fmap.save(out_dir / "flux_force_map.npz")
    current_A, gap_m = np.meshgrid(fmap.current_A, fmap.gap_m, indexing="ij")
    rows = np.column_stack([current_A.ravel(), gap_m.ravel(), fmap.flux_linkage_Wb.ravel(),
                            fmap.force_y_N.ravel(), fmap.coenergy_J.ravel()])
    np.savetxt(out_dir / "flux_force_map.csv", rows, delimiter=",", comments="", fmt="%.9g",
               header="current_A,gap_m,flux_linkage_Wb,force_y_N,coenergy_J")
    return fit


def write_moment_map(mmap: MomentMap, out_dir: Path) -> None:
    """``moment_map.npz`` and ``moment_map.csv`` (one row per solve; axis 0 pitch, 1 roll)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mmap.save(out_dir / "moment_map.npz")
    a, k, j, n = np.meshgrid(*(np.arange(s) for s in mmap.coenergy_J.shape), indexing="ij")
    rows = np.column_stack([a.ravel(), mmap.current_A[k.ravel()], mmap.gap_m[j.ravel()],
                            mmap.angle_rad[a.ravel(), j.ravel(), n.ravel()],
                            mmap.flux_linkage_Wb.ravel(), mmap.force_y_N.ravel(),
                            mmap.moment_Nm.ravel(), mmap.coenergy_J.ravel()])
    np.savetxt(out_dir / "moment_map.csv", rows, delimiter=",", comments="", fmt="%.17g",
               header="axis,current_A,gap_m,angle_rad,flux_linkage_Wb,force_y_N,moment_Nm,"
                      "coenergy_J")
