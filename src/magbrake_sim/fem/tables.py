"""Tables for the lumped and flux-map models, extracted from the complete model.

* ``L(y)`` the way Section 3.2.2 prescribes: for each gap, solve, take the coil's flux
  linkage Φ and L = Φ / i at the reference current.
* Eq 15 fit: L(y) = μ N² A_g / (l + y2 (y/y2)^α), with μ N² A_g = L(0) l; α and l are fitted
  in log space; the RMS relative residual is reported.
* Flux map ψ(i, y), force map F_y(i, y) (Maxwell stress) and co-energy W'(i, y) on a grid.

Files written to the output directory:
``inductance_table.csv`` (``gap_m,inductance_H``), ``flux_force_map.npz`` (arrays
``current_A`` (ni,), ``gap_m`` (ny,), ``flux_linkage_Wb``, ``force_y_N``, ``coenergy_J``,
``incremental_inductance_H`` (ni, ny) and ``meta`` (JSON text)), ``flux_force_map.csv`` (one
row per point: ``current_A,gap_m,flux_linkage_Wb,force_y_N,coenergy_J``) and
``alpha_fit.json``. Results are cached by a hash of geometry, materials, mesh controls and
grids.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from scipy.optimize import least_squares

from .pad import PadGeometry, air_gap_m, pad_geometry
from .post import maxwell_force
from .problem import MagnetostaticProblem

__all__ = ["TableGrid", "FluxForceMap", "compute_map", "fit_alpha", "write_tables",
           "table_key", "cached_map", "DEFAULT_GRID"]

_FORMAT_VERSION = 2  # bump when the engine changes results (2: gaps above the residual air gap)
Y2_M = 0.35  # Section 4: the gap where the field is dispersed in air


@dataclass(frozen=True)
class TableGrid:
    gaps_m: tuple[float, ...]
    currents_A: tuple[float, ...]
    reference_current_A: float = 5.0  # i for L = Φ / i (about the rig's steady current)


# Gaps are the mechanics' (0 = contact; the air gap adds the pad's residual contact_gap_m),
# dense below 1 mm where the force falls fastest (a cubic in log(y + y_s) between 0 and
# 0.5 mm alone missed the FEM force there by up to 50 %).
DEFAULT_GRID = TableGrid(
    gaps_m=(0.0, 0.0001, 0.0002, 0.0003, 0.0005, 0.0007, 0.001, 0.0015, 0.002, 0.003, 0.004,
            0.007, 0.012, 0.02, 0.035, 0.06, 0.1, 0.17, 0.35),
    currents_A=(0.0, 1.0, 2.5, 5.0, 7.5, 10.0, 15.0, 25.0, 40.0, 70.0, 100.0))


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


def table_key(pad: PadGeometry, grid: TableGrid) -> str:
    """Hash of everything that changes the tables: geometry, materials (B-H data), mesh
    controls, grids and the engine's format version."""
    geo = pad_geometry(pad, 0.001)
    blob = json.dumps([_FORMAT_VERSION, pad.to_dict(),
                       [repr(m.key()) for m in geo.materials.values()],
                       list(grid.gaps_m), list(grid.currents_A), grid.reference_current_A],
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def compute_map(pad: PadGeometry, grid: TableGrid = DEFAULT_GRID,
                progress: Callable[[str], None] | None = _progress) -> FluxForceMap:
    """Solve every (i, y) of the grid (remesh per gap, currents ascending, warm-started)."""
    currents = np.asarray(sorted(set(grid.currents_A) | {grid.reference_current_A}), float)
    gaps = np.asarray(grid.gaps_m, float)
    shape = (len(currents), len(gaps))
    psi, force, coen, linc = (np.zeros(shape) for _ in range(4))
    t0 = time.perf_counter()
    total = len(gaps) * len(currents)
    iterations = 0
    for j, y in enumerate(gaps):
        prob = MagnetostaticProblem(pad_geometry(pad, air_gap_m(pad, y)), pad.mesh_controls())
        a0 = None
        for k, i in enumerate(currents):
            sol = prob.solve({"winding": float(i)}, a0=a0)
            a0 = sol.a
            iterations += sol.newton.iterations
            psi[k, j] = sol.flux_linkage_Wb("winding")
            force[k, j] = maxwell_force(sol, "pad").force_N[1]
            coen[k, j] = sol.coenergy_J()
            linc[k, j] = sol.incremental_inductance_H()["winding"]["winding"]
            if progress:
                done = j * len(currents) + k + 1
                progress(f"fem table: [{done}/{total}] gap {y * 1e3:.2f} mm, {i:.1f} A: "
                         f"psi {psi[k, j]:.4f} Wb, F_y {force[k, j]:.1f} N "
                         f"({time.perf_counter() - t0:.0f} s, {prob.dofs} DOFs)")
    meta = {"pad": pad.to_dict(), "key": table_key(pad, grid),
            "reference_current_A": grid.reference_current_A, "newton_iterations": iterations,
            "time_s": time.perf_counter() - t0, "dofs_last": prob.dofs,
            "force": "Maxwell stress on the pad's enclosure", "sign": "attracting F_y < 0"}
    return FluxForceMap(currents, gaps, psi, force, coen, linc, meta)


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


def shipped_path(key: str) -> Path:
    return Path(__file__).resolve().parent.parent / "data" / f"fem_flux_map_{key}.npz"


def cached_map(pad: PadGeometry, grid: TableGrid = DEFAULT_GRID,
               progress: Callable[[str], None] | None = _progress) -> FluxForceMap:
    """The map from the shipped data or the user cache, computed (and cached) otherwise."""
    key = table_key(pad, grid)
    for path in (shipped_path(key), _cache_dir() / f"flux_map_{key}.npz"):
        if path.is_file():
            if progress:
                progress(f"fem table: using cached {path}")
            return FluxForceMap.load(path)
    fmap = compute_map(pad, grid, progress)
    cache = _cache_dir()
    try:
        cache.mkdir(parents=True, exist_ok=True)
        fmap.save(cache / f"flux_map_{key}.npz")
    except OSError:
        pass  # a read-only home must not stop the computation
    return fmap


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
