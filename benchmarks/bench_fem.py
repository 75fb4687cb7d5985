"""Benchmark of the complete (FEM) model: prints the figures kept in benchmarks/results_fem.md.

    python benchmarks/bench_fem.py [--quick] [--largest-min-size 0.0016]

1. One nonlinear solve at about the paper's resolution (~1600 bricks per pad model).
2. Cost growth with DOFs (nonlinear solve from zero, 10 A, 1 mm) and the fitted exponent.
3. Sparse direct solvers side by side on the same tangent matrices.
4. In the loop: FemModel for 10 pads over the 0.35 s detachment window (default: the real
   one, pad current and gap of the default rig's simulated test), time ratio
   wall/simulated, and the change that the reuses make against cold solves.
9. ``--scaling maps,4x,30x,1M``: direct vs iterative backend, one nonlinear solve per
   process (its peak RSS and CPU time), at the maps' mesh and about 4x, 30x, 45x its DOFs.
10. ``--ngsolve /tmp/ngs/bin/python``: NGSolve (its own venv, benchmarks/ngsolve_pad.py) on
   the same pad.
12. ``--ngsolve-hex /tmp/ngs/bin/python``: NGSolve on the project's own hex mesh
   (fem_export_hex.py; ``--hex-runs``), one solve per process, the same discrete problem.
11. ``--local mc1,mc4,poles2,...``: the air gap refined locally (fem/refine.py) against the
   structured mesh's ways of refining it, one solve per process (``local_mesh`` names them).
Benchmarks only: nothing here is asserted by the tests.
"""
from __future__ import annotations

import argparse
import functools
import importlib
import os
import platform
import time
from typing import Any

import numpy as np

from baseline import import_baseline
from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, air_gap_m, build_mesh, pad_geometry
from magbrake_sim.fem.assembly import assemble_tangent
from magbrake_sim.fem.models import FemModel
from magbrake_sim.fem.post import maxwell_force
from magbrake_sim.fem.solver import factorize

GAP_M = 0.001
CURRENT_A = 10.0


def pad_for_cells(target: int) -> PadGeometry:
    """The coarse-mesh controls whose quarter model is closest to ``target`` cells."""
    best: tuple[int, PadGeometry] | None = None  # (cells, pad)
    for ms in (0.006, 0.008, 0.01, 0.012):
        for g in (1.8, 2.2, 2.6, 3.0):
            p = PadGeometry(min_size_m=ms, max_size_m=0.06, growth_rate=g)
            n = build_mesh(pad_geometry(p, GAP_M), p.mesh_controls()).n_cells
            if best is None or abs(n - target) < abs(best[0] - target):
                best = (n, p)
    assert best is not None  # the grid above is not empty
    return best[1]


def timed_solve(p: PadGeometry) -> dict:
    t0 = time.perf_counter()
    prob = MagnetostaticProblem(pad_geometry(p, GAP_M), p.mesh_controls())
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    sol = prob.solve({"winding": CURRENT_A})
    t_solve = time.perf_counter() - t0
    f = maxwell_force(sol, "pad").force_N[1]
    return {"cells": prob.mesh.n_cells, "dofs": prob.dofs, "setup_s": t_setup,
            "solve_s": t_solve, "newton": sol.newton.iterations, "force_N": f,
            "psi_Wb": sol.flux_linkage_Wb("winding"), "prob": prob, "sol": sol}


def section_paper_resolution() -> None:
    p = pad_for_cells(1600)
    r = timed_solve(p)
    print("## 1. One nonlinear solve at about the paper's resolution")
    print(f"controls: min {p.min_size_m} m, max {p.max_size_m} m, growth {p.growth_rate}; "
          f"quarter model of one pad + rail + air")
    print(f"cells {r['cells']} (x4 = {4 * r['cells']} for the whole pad model), DOFs "
          f"{r['dofs']}, Newton iterations {r['newton']}, setup {r['setup_s']:.3f} s, "
          f"solve {r['solve_s']:.3f} s, F_y {r['force_N']:.1f} N, psi {r['psi_Wb']:.4f} Wb")
    d = timed_solve(PadGeometry())
    print(f"default resolution: cells {d['cells']}, DOFs {d['dofs']}, Newton {d['newton']}, "
          f"setup {d['setup_s']:.3f} s, solve {d['solve_s']:.3f} s, F_y {d['force_N']:.1f} N, "
          f"psi {d['psi_Wb']:.4f} Wb")
    print()


def section_growth(min_sizes: list[float]) -> None:
    print("## 2. Cost growth with DOFs (nonlinear, 10 A, 1 mm gap, from zero)")
    print("| min size [m] | cells | DOFs | Newton | setup [s] | solve [s] | factor [s] | "
          "F_y [N] | psi [Wb] |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for ms in min_sizes:
        p = PadGeometry(min_size_m=ms, max_size_m=max(0.02, 10 * ms), growth_rate=1.5)
        r = timed_solve(p)
        fac = factorize(_tangent(r["sol"]), "superlu")
        rows.append((r["dofs"], r["solve_s"], fac.factor_time_s, r["setup_s"]))
        print(f"| {ms} | {r['cells']} | {r['dofs']} | {r['newton']} | {r['setup_s']:.2f} | "
              f"{r['solve_s']:.2f} | {fac.factor_time_s:.2f} | {r['force_N']:.1f} | "
              f"{r['psi_Wb']:.5f} |", flush=True)
    n, ts, tf, tsu = (np.array(c) for c in zip(*rows, strict=True))
    print(f"fitted exponents (time ∝ DOFs^k): nonlinear solve k = "
          f"{np.polyfit(np.log(n), np.log(ts), 1)[0]:.2f}, one factorisation k = "
          f"{np.polyfit(np.log(n), np.log(tf), 1)[0]:.2f}, setup k = "
          f"{np.polyfit(np.log(n), np.log(tsu), 1)[0]:.2f}")
    print()


def _tangent(sol):
    prob = sol.problem
    return prob.pattern.matrix(assemble_tangent(prob.basis, sol.nu, sol.extra, sol.B))


def section_solvers(min_sizes: list[float]) -> None:
    print("## 3. Sparse direct solvers on the same SPD tangent (one factorisation + solve)")
    try:
        import pypardiso  # noqa: F401  (only whether it is installed)
        backends = ["superlu", "pardiso", "superlu_mmd", "superlu_colamd"]
    except ImportError:
        backends = ["superlu", "superlu_mmd", "superlu_colamd"]
        print("(pypardiso not installed: PARDISO not measured)")
    print("| DOFs | " + " | ".join(backends) + " |")
    print("|---|" + "---|" * len(backends))
    for ms in min_sizes:
        p = PadGeometry(min_size_m=ms, max_size_m=max(0.02, 10 * ms), growth_rate=1.5)
        prob = MagnetostaticProblem(pad_geometry(p, GAP_M), p.mesh_controls())
        sol = prob.solve({"winding": CURRENT_A})
        K = _tangent(sol)
        b = prob.rhs({"winding": 1.0})
        cells = []
        for be in backends:
            if be in ("superlu_mmd", "superlu_colamd") and prob.dofs > 40000:
                cells.append("(skipped: > 1 min)")
                continue
            t0 = time.perf_counter()
            F = factorize(K, be)
            x = F.solve(b)
            dt = time.perf_counter() - t0
            res = np.linalg.norm(K @ x - b) / np.linalg.norm(b)
            cells.append(f"{dt:.2f} s (res {res:.0e})")
            F.release()
        print(f"| {prob.dofs} | " + " | ".join(cells) + " |", flush=True)
    print()


def detachment_trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Synthetic 0.35 s window: in contact, then the gap opens to 6 mm; the current rises
    to a peak as the pad leaves (flux cannot change at once) and decays back."""
    t_det = 0.1
    y = np.where(t < t_det, 0.0, 6e-3 * np.clip((t - t_det) / 0.25, 0, 1) ** 1.5)
    i = 5.3 + 2.5 * np.where(t < t_det, 0.0, np.exp(-(t - t_det) / 0.03)
                             * (1 - np.exp(-(t - t_det) / 0.005)))
    return i, y


WINDOW_S = 0.35  # the paper's analysis window around a detachment
WINDOW_BEFORE_S = 0.1  # of which before the detachment instant


@functools.lru_cache(maxsize=1)
def _real_run() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The default rig's detachment test (config/default.yaml: 10 pads, flux_map, stiff):
    output times, pad 1's current and gap, first detachment instant."""
    from magbrake_sim import load_config, simulate
    r = simulate(load_config(None), duration_s=0.6)
    ts = r.timeseries
    return (ts["t_s"], ts["pad1_current_A"], ts["pad1_gap_m"],
            float(r.summary["detachments"][0]["t_s"]))


def real_detachment_window(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The real 0.35 s window: pad current and gap of the default rig's simulated detachment
    test (0.1 s before to 0.25 s after the first detachment), at the window times ``t``
    (linear interpolation of the 0.5 ms output; the 10 pads are identical)."""
    ts, i, y, t_det = _real_run()
    tt = t + t_det - WINDOW_BEFORE_S
    return np.interp(tt, ts, i), np.interp(tt, ts, y)


TRAJECTORIES = {"real": real_detachment_window, "synthetic": detachment_trajectory}


def load_baseline(src_dir: str):
    """The FemModel class of an older source tree (see baseline.import_baseline), so that both
    run side by side in this process."""
    return importlib.import_module(f"{import_baseline(src_dir).__name__}.fem.models").FemModel


def run_window(model_cls, p: PadGeometry, dt_s: float, trajectory=real_detachment_window,
               **options):
    """One pass over the window: (wall [s], model, per-step (F_y, ψ, L_inc) of pad 0)."""
    t = np.arange(0.0, WINDOW_S, dt_s)
    i, y = trajectory(t)
    model = model_cls(10, p, **options)
    pose = np.zeros((10, 6))
    out = []
    unique = []
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(len(t)):
        pose[:, 1] = y[k]
        st = model.evaluate(np.full(10, i[k]), pose)
        unique.append(st.stats["unique_solves"])
        out.append((st.force_N[0, 1], st.flux_linkage_Wb[0], st.incremental_inductance_H[0]))
    wall = time.perf_counter() - t0
    model.stats["cpu_s"] = time.process_time() - c0  # all threads of this process
    model.stats["unique_solves_per_step"] = (min(unique), max(unique))
    return wall, model, np.array(out)


def cold_references(p: PadGeometry, dt_s: float, samples: int = 5,
                    trajectory=real_detachment_window):
    """Cold solves (fresh mesh at the exact gap, from zero, factorised exact tangent) at
    ``samples`` evenly spread steps: {step: (F_y, ψ, L_inc)}."""
    t = np.arange(0.0, WINDOW_S, dt_s)
    i, y = trajectory(t)
    refs = {}
    for k in np.linspace(0, len(t) - 1, samples).astype(int):
        prob = MagnetostaticProblem(pad_geometry(p, air_gap_m(p, y[k])),
                                    p.mesh_controls())
        sol = prob.solve({"winding": float(i[k])}, precondition_tangent=False)
        refs[int(k)] = np.array([maxwell_force(sol, "pad").force_N[1],
                                 sol.flux_linkage_Wb("winding"),
                                 sol.incremental_inductance_H()["winding"]["winding"]])
    return refs


def section_in_loop(p: PadGeometry, dt_s: float, label: str, configs, repeats: int,
                    trajectory=real_detachment_window) -> None:
    """``configs``: [(name, FemModel class, options)], run alternately ``repeats`` times in
    this process; best wall of the repeats; changes against cold solves and between configs."""
    refs = cold_references(p, dt_s, trajectory=trajectory)
    best: dict[str, float] = {}
    best_cpu: dict[str, float] = {}
    runs: dict[str, Any] = {}
    keys = [f"{name} {options or ''}".strip() for name, _, options in configs]
    for _ in range(repeats):
        for key, (_, cls, options) in zip(keys, configs, strict=True):
            wall, model, out = run_window(cls, p, dt_s, trajectory, **options)
            if key not in best or wall < best[key]:
                best[key] = wall
            best_cpu[key] = min(best_cpu.get(key, np.inf), model.stats["cpu_s"])
            runs[key] = (model, out)
    first = keys[0]
    for name in keys:
        model, out = runs[name]
        d = np.max([np.abs(out[k] / r - 1) for k, r in refs.items()], axis=0)
        vs = np.max(np.abs(out / runs[first][1] - 1), axis=0)
        st = model.stats
        print(f"{label}, {dt_s * 1e3:g} ms, {name}: {len(out)} steps, 10 pads: "
              f"best wall {best[name]:.2f} s of {repeats}, ratio wall/simulated "
              f"{best[name] / WINDOW_S:.1f} (CPU {best_cpu[name]:.2f} s, "
              f"{best_cpu[name] / WINDOW_S:.1f}); unique solves {st['solves']} (per step "
              f"{st['unique_solves_per_step']}), step reuses {st.get('step_reuses', 0)}, "
              f"factorisations in Newton {st['newton_iterations']} (+ "
              f"{st.get('chord_refreshes', 0)} chord refreshes), residual evaluations "
              f"{st.get('residual_evaluations', '-')}, remeshes {st['remeshes']}; max "
              f"relative change vs cold solves at {len(refs)} steps: F {d[0]:.1e}, psi "
              f"{d[1]:.1e}, L_inc {d[2]:.1e}; vs {first} at every step: F {vs[0]:.1e}, psi "
              f"{vs[1]:.1e}, L_inc {vs[2]:.1e}; load average now {os.getloadavg()[0]:.1f}",
              flush=True)


def coupled(steps: tuple[float, ...], repeats: int = 1) -> None:
    """Section 6: the complete model in the coupled simulation (``simulate(model="fem",
    method="fixed")``, the partitioned scheme the ROS graph runs per tick) on the same kind of
    window as bench_core (settled in contact with flux_map, then a pull ramp that detaches
    the pads ~0.1 s in), beside flux_map at the same step. The scheme evaluates the model
    twice per step (loads at the new currents and old pose, then the state at the new pose),
    so after the detachment it solves about twice per step where section 4 solves once."""
    from bench_core import window_case
    print("## 6. Coupled simulation: simulate(method='fixed') on the 0.35 s window, 10 pads")
    print(f"{'model':9s} {'step_s':>8s} {'wall_s':>7s} {'wall/sim':>9s} {'cpu/sim':>8s} "
          f"{'FEM solves':>10s} {'peak_A':>8s} {'t_peak_s':>9s} {'detach_N':>9s} {'load':>5s}")
    for dt in steps:
        for model in ("flux_map", "fem"):
            run = window_case(model, 10, "fixed", settle_model="flux_map",
                              changes={"simulation.fixed_step_s": dt})
            best = min((run() for _ in range(repeats)), key=lambda r: r[0])
            wall, result, cpu = best
            s = result.summary
            solves = getattr(result.rig.em, "stats", {}).get("solves", "")
            first = s["pad_detachments"][0] if s["pad_detachments"] else {"load_cell_N": np.nan}
            print(f"{model:9s} {dt:8.1e} {wall:7.2f} {wall / WINDOW_S:9.2f} "
                  f"{cpu / WINDOW_S:8.2f} {solves!s:>10s} {s['peak_current_A']:8.2f} "
                  f"{s['t_peak_current_s']:9.4f} {first['load_cell_N']:9.1f} "
                  f"{os.getloadavg()[0]:5.1f}", flush=True)


# section 9: the maps' mesh (the default pad controls) and about 4x, 30x and 45x its gauged
# DOFs, by scaling its min and max element sizes
SCALING_SIZES = {"maps": 1.0, "4x": 0.38, "30x": 0.13, "1M": 0.11}


def scaling_pad(size: str) -> PadGeometry:
    """The pad of a named size, or of a number: the factor on the default element sizes."""
    d = PadGeometry()
    s = SCALING_SIZES[size] if size in SCALING_SIZES else float(size)
    return PadGeometry(min_size_m=d.min_size_m * s, max_size_m=d.max_size_m * s)


def peak_rss_bytes() -> int:
    """This process's peak resident set (VmHWM)."""
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return -1


def timed_scaling_solve(size: str, backend: str, gap_m: float, current_A: float
                        ) -> tuple[Any, Any, dict]:
    """The default pad at ``size`` built and solved from zero in this process: the problem,
    the solution and their figures (set-up and solve wall time, solve CPU time, mesh sizes)."""
    p = scaling_pad(size)
    t0 = time.perf_counter()
    prob = MagnetostaticProblem(pad_geometry(p, gap_m), p.mesh_controls(), backend=backend)
    t_setup = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    sol = prob.solve({"winding": current_A})
    t_solve, c_solve = time.perf_counter() - t0, time.process_time() - c0
    return prob, sol, {"size": size, "backend": getattr(prob.backend, "name", prob.backend),
                       "cg_last": getattr(sol.newton.last_factor, "iterations", None),
                       "cells": prob.mesh.n_cells, "unknowns": prob.dofs, "setup_s": t_setup,
                       "solve_s": t_solve, "solve_cpu_s": c_solve,
                       "newton": sol.newton.iterations}


def one_scaling_solve(size: str, backend: str) -> dict:
    """One nonlinear solve from zero (10 A, 1 mm) in this process: its figures and peak RSS."""
    from magbrake_sim.fem.mesh import estimate_memory_bytes
    prob, sol, figures = timed_scaling_solve(size, backend, GAP_M, CURRENT_A)
    f = maxwell_force(sol, "pad").force_N[1]
    return {**figures, "force_N": float(f), "psi_Wb": sol.flux_linkage_Wb("winding"),
            "peak_rss_B": peak_rss_bytes(),
            "estimate_B": estimate_memory_bytes(prob.mesh.n_cells, prob.backend),
            "load": os.getloadavg()[0]}


def section_scaling(sizes: list[str], backends: list[str]) -> None:
    """Each solve in its own process (``--one-solve``), so that its peak RSS is its own."""
    import json
    import subprocess
    import sys
    print("## 9. Direct vs iterative: one nonlinear solve per process (10 A, 1 mm, from zero)")
    print("| mesh | backend | cells | unknowns | Newton | CG its (last step) | setup [s] | "
          "solve wall [s] | solve CPU [s] | peak RSS [GiB] | estimate [GiB] | F_y [N] | psi [Wb] | "
          "load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for size in sizes:
        for backend in backends:
            out = subprocess.run([sys.executable, __file__, "--one-solve", size, backend],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                print(f"| {size} | {backend} | failed: "
                      f"{(out.stderr.strip().splitlines() or ['?'])[-1]} |", flush=True)
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"| {size} | {r['backend']} | {r['cells']} | {r['unknowns']} | {r['newton']} "
                  f"| {r['cg_last']} | {r['setup_s']:.2f} | {r['solve_s']:.2f} | "
                  f"{r['solve_cpu_s']:.2f} | "
                  f"{r['peak_rss_B'] / 2**30:.2f} | {r['estimate_B'] / 2**30:.2f} | "
                  f"{r['force_N']:.2f} | {r['psi_Wb']:.5f} | {r['load']:.1f} |", flush=True)
    print()


LOCAL_MARGIN_M = 0.005  # section 11: the refined box's margin around the pole faces
LOCAL_CURRENT_A = 5.0  # section 11: section 7's case


def local_mesh(spec: str, gap_m: float) -> tuple[Any, Any, int]:
    """Section 11's meshes of the default pad at air gap ``gap_m``, all from the maps' mesh
    (``PadGeometry()`` controls; the gap has 2 cells, one each side of the pad enclosure's
    face): ``mcK`` structured with min_cells_per_interval K (every interval K times finer,
    the gap 2K cells); ``planesK`` structured with the gap alone cut into 2K cells by extra y
    planes across the whole model; ``minK`` structured with min_size_m K/10 mm (finer cells
    at every iron and winding face); ``subK`` every cell split into K³ (uniform refinement);
    ``polesL`` the gap under the pole faces (plus LOCAL_MARGIN_M around them) refined
    locally L levels (2^(L+1) cells across); ``boxL`` the same box grown by LOCAL_MARGIN_M
    into the iron and air above and below the gap; ``layerL`` the whole gap layer refined L
    levels. Returns (geometry, mesh controls, subdivide)."""
    from dataclasses import replace

    from magbrake_sim.fem.mesh import RefineRegion

    p = PadGeometry()
    geo = pad_geometry(p, gap_m)
    controls = p.mesh_controls()
    kind, k = spec.rstrip("0123456789"), int(spec[len(spec.rstrip("0123456789")):])
    g = max(gap_m, p.contact_gap_m)
    L, wp, slot, m = p.pad_length_m, p.pole_width_m, p.slot_width_m, LOCAL_MARGIN_M
    if kind == "mc":
        return geo, replace(controls, min_cells_per_interval=k), 1
    if kind == "planes":
        cuts = [g * j / (2 * k) for j in range(1, 2 * k) if j != k]
        return replace(geo, planes=[[0.0], cuts, [0.0]]), controls, 1
    if kind == "min":
        return geo, replace(controls, min_size_m=k * 1e-4), 1
    if kind == "sub":
        return geo, controls, k
    if kind in ("poles", "box"):
        grow = m if kind == "box" else 0.0
        box = RefineRegion((-L / 2 - m, -grow, slot / 2 - m),
                           (L / 2 + m, g + grow, slot / 2 + wp + m), k)
        return geo, replace(controls, refine=(box,)), 1
    if kind == "layer":
        return geo, replace(controls, refine=(RefineRegion((-1.0, 0.0, -1.0), (1.0, g, 1.0),
                                                           k),)), 1
    raise SystemExit(f"--local: unknown mesh {spec!r} (mcK, planesK, minK, subK, polesL, "
                     f"boxL, layerL)")


def one_local_solve(spec: str, gap_m: float, backend: str) -> dict:
    """One nonlinear solve from zero on a section-11 mesh in this process."""
    from magbrake_sim.fem.mesh import estimate_memory_bytes
    from magbrake_sim.fem.post import volume_force
    geo, controls, subdivide = local_mesh(spec, gap_m)
    t0 = time.perf_counter()
    mesh = build_mesh(geo, controls, subdivide=subdivide, backend=backend)
    prob = MagnetostaticProblem(geo, controls, mesh=mesh, backend=backend)
    t_setup = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    sol = prob.solve({"winding": LOCAL_CURRENT_A})
    t_solve, c_solve = time.perf_counter() - t0, time.process_time() - c0
    return {"mesh": spec, "gap_m": gap_m, "backend": getattr(prob.backend, "name", backend),
            "cells": prob.mesh.n_cells, "unknowns": prob.dofs, "setup_s": t_setup,
            "solve_s": t_solve, "solve_cpu_s": c_solve, "newton": sol.newton.iterations,
            "mst_N": float(maxwell_force(sol, "pad").force_N[1]),
            "volume_N": float(volume_force(sol, "pad").force_N[1]),
            "psi_Wb": sol.flux_linkage_Wb("winding"), "peak_rss_B": peak_rss_bytes(),
            "estimate_B": estimate_memory_bytes(prob.mesh.n_cells, prob.backend),
            "cg_last": (getattr(sol.newton.last_factor, "iterations", None) or [None])[-1],
            "load": os.getloadavg()[0]}


def section_local(specs: list[str], gaps: list[float], backend: str) -> None:
    """Each solve in its own process (``--one-local``); deviations from the last mesh's."""
    import json
    import subprocess
    import sys
    print(f"## 11. Local refinement of the air gap ({LOCAL_CURRENT_A:g} A, one solve per "
          f"process, {backend})")
    for gap in gaps:
        rows = []
        for spec_backend in specs:
            # MESH@BACKEND: this mesh with another backend than the section's
            spec, _, own = spec_backend.partition("@")
            out = subprocess.run([sys.executable, __file__, "--one-local", spec, str(gap),
                                  own or backend], capture_output=True, text=True)
            if out.returncode != 0:
                print(f"# {spec} at {gap} m failed: "
                      f"{(out.stderr.strip().splitlines() or ['?'])[-1]}", flush=True)
                continue
            rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            r = rows[-1]
            print(f"# {spec} {gap} m: {r['unknowns']} unknowns, {r['solve_s']:.1f} s", flush=True)
        if not rows:
            continue
        ref = rows[-1]
        print(f"\nair gap {gap * 1e3:g} mm (deviations from {ref['mesh']})\n")
        print("| mesh | backend | cells | unknowns | Newton | CG its (last) | setup [s] | "
              "solve wall [s] | solve CPU [s] | peak RSS [GiB] | estimate [GiB] | mst F_y [N] | "
              "volume F_y [N] | ψ [Wb] | mst − ref | volume − ref | ψ − ref | load |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"
              "---:|---:|")
        for r in rows:
            dev = [f"{(r[k] - ref[k]) / abs(ref[k]) * 100:+.2f} %"
                   for k in ("mst_N", "volume_N", "psi_Wb")]
            print(f"| {r['mesh']} | {r['backend']} | {r['cells']} | {r['unknowns']} | "
                  f"{r['newton']} | {r['cg_last'] if r['cg_last'] is not None else '–'} | "
                  f"{r['setup_s']:.2f} | {r['solve_s']:.2f} | {r['solve_cpu_s']:.2f} | "
                  f"{r['peak_rss_B'] / 2**30:.2f} | {r['estimate_B'] / 2**30:.2f} | "
                  f"{r['mst_N']:.3f} | {r['volume_N']:.3f} | {r['psi_Wb']:.5f} | "
                  f"{' | '.join(dev)} | {r['load']:.1f} |", flush=True)
        print()


def export_pad(p: PadGeometry, path: str) -> None:
    """The pad at GAP_M and CURRENT_A as benchmarks/ngsolve_pad.py reads it (JSON): the
    modelled part's domain, boxes, the winding's rectangles and turn density, the pad's
    enclosure, the symmetry planes and the B-H curves sampled from the project's own."""
    import json
    geo = pad_geometry(p, GAP_M)
    lo, hi = (np.array(v, float) for v in geo.domain)
    planes = geo.symmetry_kinds()
    for s in planes:
        lo[s.axis] = s.value
    body_of = {name: b.name for b in geo.bodies for name in b.boxes}
    coil = geo.coils[0]
    (iu0, iv0), (iu1, iv1) = coil.inner
    (ou0, ov0), (ou1, ov1) = coil.outer
    u, v, w = coil.uvw

    def coil_box(r0, r1):
        blo, bhi = np.zeros(3), np.zeros(3)
        blo[[u, v, w]] = r0[0], r0[1], coil.extent[0]
        bhi[[u, v, w]] = r1[0], r1[1], coil.extent[1]
        return [blo.tolist(), bhi.tolist()]

    bh = {}
    for name, m in geo.materials.items():
        if m.kind == "nonlinear" and m.bh is not None:
            b_pts = np.concatenate([np.linspace(0.0, float(m.bh.nodes_b[-1]) * 1.2, 400),
                                    [float(m.bh.nodes_b[-1]) * 1.2 + 1.0, 10.0]])
            h_pts = m.bh.evaluate(b_pts)[0]
            bh[name] = {"b": b_pts.tolist(), "h": h_pts.tolist()}
    enc_lo, enc_hi = geo.enclosure(next(b for b in geo.bodies if b.name == "pad"))
    spec = {"domain": [lo.tolist(), hi.tolist()],
            "symmetry": [{"axis": s.axis, "kind": s.kind} for s in planes],
            "boxes": [{"lo": list(b.lo), "hi": list(b.hi), "material": b.material,
                       "body": body_of.get(b.name)} for b in geo.boxes],
            "coil": {"uvw": [u, v, w], "inner": coil.inner, "outer": coil.outer,
                     "extent": coil.extent, "turns": coil.turns},
            "winding_outer": coil_box((ou0, ov0), (ou1, ov1)),
            "winding_inner": coil_box((iu0, iv0), (iu1, iv1)),
            "pad_enclosure_box": [list(map(float, enc_lo)), list(map(float, enc_hi))],
            "gap_box": [[float(enc_lo[0]), 0.0, float(enc_lo[2])],
                        [float(enc_hi[0]), float(enc_lo[1]), float(enc_hi[2])]],
            "bh": bh, "current_A": CURRENT_A}
    with open(path, "w") as fh:
        json.dump(spec, fh)


def section_ngsolve(python: str, runs: list[tuple[str, ...]]) -> None:
    """NGSolve on the same pad, one process per run (MAXH, FINE_H, ORDER[, GAP_H])."""
    import json
    import subprocess
    import tempfile
    here = os.path.dirname(os.path.abspath(__file__))
    with tempfile.TemporaryDirectory() as tmp:
        spec = os.path.join(tmp, "pad.json")
        export_pad(PadGeometry(), spec)
        print("## 10. NGSolve on the same pad (10 A, 1 mm; one thread, sparse Cholesky)")
        print("| maxh [m] | fine h [m] | gap h [m] | order | elements | DOFs | Newton | "
              "solve wall [s] | solve CPU [s] | peak RSS [GiB] | F_y [N] | psi [Wb] | load |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for run in runs:
            out = subprocess.run([python, os.path.join(here, "ngsolve_pad.py"), spec, *run],
                                 capture_output=True, text=True,
                                 env={**os.environ, "OMP_NUM_THREADS": "1"})
            if out.returncode != 0:
                print(f"| {' | '.join(run)} | failed: "
                      f"{(out.stderr.strip().splitlines() or ['?'])[-1]} |", flush=True)
                continue
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"| {r['maxh_m']} | {r['fine_h_m']} | {r['gap_h_m']} | {r['order']} | "
                  f"{r['elements']} | {r['dofs']} | "
                  f"{r['newton']} | {r['solve_s']:.2f} | {r['solve_cpu_s']:.2f} | "
                  f"{r['peak_rss_B'] / 2**30:.2f} | {r['force_N'][1]:.2f} | "
                  f"{r['psi_Wb']:.5f} | {os.getloadavg()[0]:.1f} |", flush=True)
    print()


# section 12: NGSolve on the project's own hex mesh (fem_export_hex.py, ngsolve_pad.py --hex),
# runs SIZE:PROJECT_BACKEND:NGSOLVE_SOLVER
HEX_RUNS = "maps:superlu:direct,4x:superlu:direct,4x:iterative:cg,30x:iterative:cg"
ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


def section_ngsolve_hex(python: str, runs: list[tuple[str, str, str]]) -> None:
    """Each run: the project's solve in one process (``--one-hex``, which exports its mesh),
    then NGSolve's on that mesh in another, one thread each; a row per code and the
    differences of ψ and of the weighted-volume F_y (the same discrete problem)."""
    import json
    import subprocess
    import sys
    import tempfile
    here = os.path.dirname(os.path.abspath(__file__))
    env = {**os.environ, **ONE_THREAD}
    print("## 12. NGSolve on the project's hex mesh (10 A, 1 mm; one thread per process)")
    print("| mesh | code | solver | cells | unknowns | Newton | CG its (project: last step) | "
          "setup [s] | solve wall [s] | solve CPU [s] | peak RSS [GiB] | F_y volume [N] | "
          "F_y mst [N] | psi [Wb] | dpsi | dF_y | CPU ratio | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for size, backend, solver in runs:
            npz = os.path.join(tmp, f"{size}.npz")
            rows = []
            for cmd in ([sys.executable, os.path.abspath(__file__), "--one-hex", size, backend,
                         npz], [python, os.path.join(here, "ngsolve_pad.py"), "--hex", npz,
                                solver]):
                out = subprocess.run(cmd, capture_output=True, text=True, env=env)
                if out.returncode != 0:
                    tail = (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[-1]
                    print(f"| {size} | {os.path.basename(cmd[1])} | failed: {tail} |",
                          flush=True)
                    break
                rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
            if len(rows) == 2:
                os.remove(npz)
            ref = rows[0] if rows else {}
            for r in rows:
                last = r.get("cg_last")  # the project's: per CG solve of its last Newton step
                its = r.get("cg_its") or (list(np.atleast_1d(last)) if last else [])
                cg = "–" if not its else str(its[0]) if min(its) == max(its) else \
                    f"{min(its)}-{max(its)}"
                mst = f"{r['mst_N']:.4f}" if "mst_N" in r else "–"
                d = [f"{(r[k] - ref[k]) / abs(ref[k]):+.1e}" for k in ("psi_Wb", "volume_N")]
                print(f"| {size} | {r['code']} | {r.get('backend', r.get('solver'))} | "
                      f"{r['cells']} | {r['unknowns']} | {r['newton']} | {cg} | "
                      f"{r['setup_s']:.2f} | {r['solve_s']:.2f} | {r['solve_cpu_s']:.2f} | "
                      f"{r['peak_rss_B'] / 2**30:.2f} | {r['volume_N']:.4f} | "
                      f"{mst} | {r['psi_Wb']:.7f} | {d[0]} | "
                      f"{d[1]} | {r['solve_cpu_s'] / ref['solve_cpu_s']:.2f} | "
                      f"{r['load']:.1f} |", flush=True)
    print()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small sizes only")
    ap.add_argument("--only-loop", action="store_true", help="section 4 only")
    ap.add_argument("--largest-min-size", type=float, default=0.0016)
    ap.add_argument("--baseline-src", default=None,
                    help="section 4: also run the FemModel of this older source tree "
                         "(DIR/src/magbrake_sim) side by side")
    ap.add_argument("--repeats", type=int, default=3, help="section 4: best of N")
    ap.add_argument("--skip-default-mesh", action="store_true",
                    help="section 4: paper-resolution mesh only")
    ap.add_argument("--steps", default="0.005,0.01",
                    help="section 4: time steps [s], comma-separated")
    ap.add_argument("--coupled", action="store_true",
                    help="section 6 only: the complete model in the coupled simulation at "
                         "--steps, beside flux_map")
    ap.add_argument("--trajectory", choices=sorted(TRAJECTORIES), default="real",
                    help="section 4: the default rig's simulated detachment (real) or the "
                         "synthetic one of earlier results")
    ap.add_argument("--scaling", default=None, metavar="SIZES",
                    help="section 9 only: direct vs iterative at these sizes, comma-separated "
                         f"from {', '.join(SCALING_SIZES)}")
    ap.add_argument("--backends", default="superlu,iterative",
                    help="section 9: the solver backends")
    ap.add_argument("--one-solve", nargs=2, metavar=("SIZE", "BACKEND"),
                    help="section 9's single solve (JSON on stdout)")
    ap.add_argument("--ngsolve", default=None, metavar="PYTHON",
                    help="section 10 only: NGSolve on the same pad, run by this interpreter "
                         "(a venv with ngsolve, e.g. /tmp/ngs/bin/python)")
    ap.add_argument("--ngsolve-runs", default="0.04:0.01:2,0.04:0.008:2,0.04:0.008:2:0.0015",
                    help="section 10: MAXH:FINE_H:ORDER[:GAP_H],... [m]")
    ap.add_argument("--local", default=None, metavar="MESHES",
                    help="section 11 only: these meshes (local_mesh), comma-separated, the "
                         "reference last")
    ap.add_argument("--local-gaps", default="0.001,0.003", help="section 11: air gaps [m]")
    ap.add_argument("--local-backend", default="superlu", help="section 11: solver backend")
    ap.add_argument("--one-local", nargs=3, metavar=("MESH", "GAP", "BACKEND"),
                    help="section 11's single solve (JSON on stdout)")
    ap.add_argument("--ngsolve-hex", default=None, metavar="PYTHON",
                    help="section 12 only: NGSolve on the project's hex mesh, run by this "
                         "interpreter")
    ap.add_argument("--hex-runs", default=HEX_RUNS,
                    help="section 12: SIZE:PROJECT_BACKEND:NGSOLVE_SOLVER,... (NGSolve's "
                         "solver: direct or cg)")
    ap.add_argument("--one-hex", nargs=3, metavar=("SIZE", "BACKEND", "NPZ"),
                    help="section 12's project solve (JSON on stdout), its mesh to NPZ")
    args = ap.parse_args()
    if args.one_hex:
        import json

        from fem_export_hex import project_hex_solve
        size, backend, npz = args.one_hex
        print(json.dumps(project_hex_solve(size, backend, GAP_M, CURRENT_A, npz)))
        return
    if args.ngsolve_hex:
        return section_ngsolve_hex(args.ngsolve_hex, [tuple(r.split(":"))
                                                      for r in args.hex_runs.split(",")])
    if args.one_local:
        import json
        print(json.dumps(one_local_solve(args.one_local[0], float(args.one_local[1]),
                                         args.one_local[2])))
        return
    if args.local:
        return section_local(args.local.split(","),
                             [float(g) for g in args.local_gaps.split(",")], args.local_backend)
    if args.ngsolve:
        return section_ngsolve(args.ngsolve, [tuple(r.split(":"))
                                              for r in args.ngsolve_runs.split(",")])
    if args.one_solve:
        import json
        print(json.dumps(one_scaling_solve(*args.one_solve)))
        return
    if args.scaling:
        return section_scaling(args.scaling.split(","), args.backends.split(","))
    print(f"# bench_fem on {platform.processor() or platform.machine()}, "
          f"{platform.python_version()}, numpy {np.__version__}; load average at start "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print()
    loop = dict(baseline_src=args.baseline_src, repeats=args.repeats,
                default_mesh=not args.skip_default_mesh, trajectory=args.trajectory,
                steps=tuple(float(v) for v in args.steps.split(",")))
    if args.coupled:
        return coupled(loop["steps"], args.repeats)
    if args.only_loop:
        return in_loop(**loop)
    section_paper_resolution()
    sizes = [0.008, 0.006, 0.004, 0.003] if args.quick else \
        [0.008, 0.006, 0.004, 0.003, 0.0022, args.largest_min_size]
    section_growth(sizes)
    section_solvers([0.008, 0.004, 0.0025] if not args.quick else [0.008, 0.004])
    in_loop(**loop)


def in_loop(baseline_src: str | None = None, repeats: int = 3, default_mesh: bool = True,
            steps: tuple[float, ...] = (0.005, 0.01), trajectory: str = "real") -> None:
    print(f"## 4. In the loop (FemModel, 10 identical pads, normal problem, {trajectory} "
          f"0.35 s detachment window)")
    traj = TRAJECTORIES[trajectory]
    coarse = pad_for_cells(1600)
    base: list[tuple[str, Any, dict[str, Any]]] = (
        [("baseline", load_baseline(baseline_src), {})] if baseline_src else [])
    for dt in steps:
        section_in_loop(coarse, dt, "paper-resolution mesh", base + [
            ("current", FemModel, {}),
            ("current", FemModel, {"step_reuse_rtol": 0.0}),
        ], repeats, traj)
    if default_mesh:
        section_in_loop(PadGeometry(), 0.005, "default mesh",
                        base + [("current", FemModel, {})], 1, traj)


if __name__ == "__main__":
    main()
