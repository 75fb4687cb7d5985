"""``magbrake fem solve GEOMETRY.yaml`` and ``magbrake fem table --config RIG --out DIR``."""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError

if TYPE_CHECKING:
    from .mesh import MeshControls

__all__ = ["register"]

# post.FORCE_METHODS (not imported here, so that `magbrake --help` does not load the solver)
_FORCE_METHODS = ("mst", "volume", "virtual-work")



def _ratio(text: str) -> float:
    """A dimensionless number (argparse type; the physical options are ``float`` with units)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None


# MeshControls fields offered on the command line: (name, type, help)
_MESH_OPTIONS = (
    ("min_size_m", float, "smallest cells, at the faces of iron and windings [m]"),
    ("max_size_m", float, "largest cells, far in the air [m]"),
    ("growth_rate", _ratio, "size ratio of neighbouring cells (> 1)"),
    ("min_cells_per_interval", int, "at least this many cells between two mesh planes (e.g. "
                                    "across an air gap; default 1)"),
    ("memory_fraction", _ratio, "share of the available memory the solve may plan to use "
                                "(default 0.5); a mesh estimated above it is refused"),
)


def register(subparsers: argparse._SubParsersAction) -> None:
    fem = subparsers.add_parser("fem", help="3D magnetostatic FEM of the pad (complete model)")
    sub = fem.add_subparsers(dest="fem_command", metavar="FEM_COMMAND")
    fem.set_defaults(func=lambda args: (fem.print_help(), 2)[1])

    solve = sub.add_parser(
        "solve", help="solve one geometry file and print forces and fluxes",
        description="Solve one geometry file. In a parametric pad file, pad.gap_m is the "
                    "magnetic air gap between pole faces and rail head (at least the pad's "
                    "contact_gap_m, 0.1 mm by default: a smaller value is raised to it with a "
                    "warning); the simulation's mechanical gap y corresponds to the air gap "
                    "contact_gap_m + max(y, 0).")
    solve.add_argument("geometry", type=Path,
                       help="geometry YAML (see config/fem/pad.yaml, config/fem/c_core.yaml)")
    solve.add_argument("--current", type=float, default=None,
                       help="current of every coil [A] (default: each coil's current_A)")
    solve.add_argument("--force-method", choices=(*_FORCE_METHODS, "both"), default="mst",
                       help="mst: Maxwell stress on each body's enclosure (default); volume: "
                            "weighted-volume Maxwell stress over the air around the body; "
                            "virtual-work: co-energy difference of the body moved by mesh "
                            "deformation (2 solves per force or moment component); both: mst "
                            "and virtual-work with their relative difference")
    solve.add_argument("--mesh-only", action="store_true",
                       help="build the mesh and print cells, DOFs (the gauged unknowns of the "
                            "direct solvers) and the memory estimate for the file's solver "
                            "backend; no solve")
    mesh = solve.add_argument_group("mesh settings (override the file's mesh: keys)")
    for name, kind, text in _MESH_OPTIONS:
        mesh.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind, default=None,
                          help=text)
    mesh.add_argument("--subdivide", type=int, default=1, metavar="N",
                      help="split every cell into N³ (uniform refinement; default 1)")
    mesh.add_argument("--refine", type=_refine_region, action="append", default=None,
                      metavar="X0,Y0,Z0,X1,Y1,Z1[:LEVELS]",
                      help="refine the cells overlapping this box [m] locally, LEVELS times "
                           "(default 1; split into 8 with hanging-node constraints); "
                           "repeatable, added to the file's mesh: refine: regions; write "
                           "--refine=-1,... when the box starts with a minus sign")
    solve.add_argument("--json", action="store_true", help="print one JSON object")
    solve.add_argument("--vtk", type=Path, default=None, metavar="FILE",
                       help="write the mesh and cell fields (B [T], H [A/m], |B|, material) as "
                            "a legacy ASCII VTK unstructured grid (.vtk, read by ParaView; "
                            "another suffix is replaced by .vtk)")
    solve.add_argument("--png", type=Path, default=None, metavar="FILE",
                       help="write |B| and field lines on the section x = 0 (PNG)")
    solve.set_defaults(func=_solve)

    table = sub.add_parser("table", help="L(y) table, Eq 15 fit, flux and force maps")
    table.add_argument("--config", type=Path, required=True,
                       help="rig YAML (reads pads.defaults.turns, "
                            "electromagnetic.magnetic_circuit pole sizes, "
                            "electromagnetic.fem.pad) or a parametric pad geometry YAML")
    table.add_argument("--out", type=Path, required=True, help="output directory")
    table.add_argument("--reference-current", type=float, default=None,
                       help="current for L = Φ/i [A] (default 5 A)")
    table.add_argument("--moments", action="store_true",
                       help="also the moment map (pitch and roll; moment_map.npz/.csv); on "
                            "the default grids the flux_map model then uses it for this pad")
    table.add_argument("--gaps", default=None, metavar="M,M,...",
                       help="the maps' gaps [m] (default: the built-in grids)")
    table.add_argument("--currents", default=None, metavar="A,A,...",
                       help="the maps' currents [A], starting at 0 (default: the built-in grids)")
    table.add_argument("--jobs", type=int, default=1, metavar="N",
                       help="solve on N local worker processes (default 1: in this process)")
    table.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="solve on the Dask cluster of this scheduler (e.g. "
                            "tcp://host:8786; needs dask.distributed, and magbrake on the "
                            "workers); the solves are cached here as they finish")
    table.set_defaults(func=_table)


def _refine_region(text: str) -> Any:
    """``X0,Y0,Z0,X1,Y1,Z1[:LEVELS]`` as a mesh.RefineRegion (argparse type)."""
    from .mesh import RefineRegion

    box, _, levels = text.partition(":")
    try:
        v = [float(x) for x in box.split(",")]
        n = int(levels) if levels else 1
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X0,Y0,Z0,X1,Y1,Z1[:LEVELS], found "
                                         f"{text!r}") from None
    if len(v) != 6:
        raise argparse.ArgumentTypeError(f"expected 6 coordinates before ':', found {len(v)} "
                                         f"in {text!r}")
    try:
        return RefineRegion((v[0], v[1], v[2]), (v[3], v[4], v[5]), n)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _controls(args: argparse.Namespace, controls: "MeshControls") -> "MeshControls":
    """The file's mesh controls with the command line's overrides."""
    from .io import checked_controls

    changes: dict[str, Any] = {name: getattr(args, name) for name, _, _ in _MESH_OPTIONS
                               if getattr(args, name) is not None}
    if getattr(args, "refine", None):
        changes["refine"] = tuple(controls.refine) + tuple(args.refine)
    return checked_controls(replace(controls, **changes), "command line") if changes \
        else controls


def _mesh_report(mesh, dofs: int, controls: "MeshControls", backend: str) -> dict[str, Any]:
    from .mesh import available_memory_bytes, estimate_memory_bytes

    need = estimate_memory_bytes(mesh.n_cells, backend)
    allowed = available_memory_bytes() * controls.memory_fraction
    return {"cells": mesh.n_cells, "shape": list(mesh.shape), "dofs": dofs,
            "memory_estimate_bytes": need, "memory_allowed_bytes": int(allowed),
            "memory_fraction": controls.memory_fraction, "backend": backend}


def _solve(args: argparse.Namespace) -> int:
    from .gauge import free_dofs
    from .io import load_geometry_file
    from .mesh import build_mesh
    from .post import body_forces
    from .problem import MagnetostaticProblem
    from .refine import RefinedMesh

    if args.subdivide < 1:
        raise ConfigError(f"--subdivide: expected an integer >= 1, found {args.subdivide}")
    spec = load_geometry_file(args.geometry)
    for note in spec.warnings:
        print(f"fem solve: warning: {note}", file=sys.stderr)
    geo = spec.geometry
    if args.current is not None:
        geo = geo.with_currents({c.name: args.current for c in geo.coils})
    controls = _controls(args, spec.controls)
    backend = str(spec.solver.get("backend", "superlu"))
    t0 = time.perf_counter()
    mesh = build_mesh(geo, controls, check_memory=not args.mesh_only, subdivide=args.subdivide,
                      backend=backend)
    if args.png and isinstance(mesh, RefinedMesh):
        raise ConfigError("--png: the section picture needs the structured mesh (no refine "
                          "regions); --vtk writes a locally refined mesh")
    if args.mesh_only:
        if isinstance(mesh, RefinedMesh):
            dofs = int(mesh.unknowns(iterative=backend == "iterative")[1].shape[1])
        else:
            dofs = int(np.count_nonzero(free_dofs(mesh.edge_nodes(), mesh.dirichlet_edges,
                                                  len(mesh.nodes))))
        report = _mesh_report(mesh, dofs, controls, backend)
        if args.json:
            print(json.dumps({"name": geo.name, **report}))
            return 0
        fits = "fits" if report["memory_estimate_bytes"] <= report["memory_allowed_bytes"] \
            else "does NOT fit (raise memory_fraction or coarsen the mesh)"
        grid = "x".join(map(str, report["shape"]))
        if isinstance(mesh, RefinedMesh):
            grid = f"{grid}, refined locally to level {mesh.depth}"
        print(f"{geo.name}: {report['cells']} cells ({grid}), {dofs} DOFs, memory estimate "
              f"{report['memory_estimate_bytes'] / 2**30:.2f} GiB of "
              f"{report['memory_allowed_bytes'] / 2**30:.2f} GiB allowed (memory_fraction "
              f"{controls.memory_fraction:g}, {backend} solver): {fits}")
        return 0
    prob = MagnetostaticProblem(geo, controls, mesh=mesh, backend=backend)
    sol = prob.solve(rtol=float(spec.solver.get("rtol", 2.5e-6)),
                     max_iterations=int(spec.solver.get("max_iterations", 30)))
    methods = ("mst", "virtual-work") if args.force_method == "both" else (args.force_method,)
    forces = {m: body_forces(sol, m) for m in methods}
    solve_time = time.perf_counter() - t0
    t1 = time.perf_counter()
    L = sol.incremental_inductance_H()
    inductance_time = time.perf_counter() - t1
    bodies: dict[str, Any] = {}
    for b in geo.bodies:
        first = forces[methods[0]][b.name]
        entry: dict[str, Any] = {"force_N": first.force_N.tolist(),
                                 "moment_Nm": first.moment_Nm.tolist(),
                                 "force_method": methods[0]}
        if len(methods) > 1:
            entry["by_method"] = {m: {"force_N": forces[m][b.name].force_N.tolist(),
                                      "moment_Nm": forces[m][b.name].moment_Nm.tolist()}
                                  for m in methods}
            entry["relative_difference"] = _relative_difference(
                forces[methods[1]][b.name].force_N, first.force_N)
        bodies[b.name] = entry
    out: dict[str, Any] = {
        "bodies": bodies,
        "coils": {c.name: {"flux_linkage_Wb": sol.flux_linkage_Wb(c.name),
                           "inductance_H": L[c.name][c.name], "current_A": c.current_A}
                  for c in geo.coils},
        "dofs": prob.dofs, "cells": prob.mesh.n_cells,
        "newton_iterations": sol.newton.iterations,
        "newton_residuals": sol.newton.residuals,
        "energy_J": sol.energy_J(), "coenergy_J": sol.coenergy_J(),
        "solve_time_s": solve_time, "inductance_time_s": inductance_time,
        "warnings": spec.warnings,
    }
    if args.vtk or args.png:
        from .export import write_png, write_vtk
        if args.vtk:
            print(f"fem solve: wrote {write_vtk(sol, args.vtk)}", file=sys.stderr)
        if args.png:
            write_png(sol, args.png)
            print(f"fem solve: wrote {args.png}", file=sys.stderr)
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"{geo.name}: {prob.mesh.n_cells} cells, {prob.dofs} DOFs, "
          f"{sol.newton.iterations} Newton iterations, residuals "
          f"{', '.join(f'{r:.2e}' for r in sol.newton.residuals)}; field and force "
          f"{solve_time:.2f} s, inductance {inductance_time:.2f} s")
    for n, entry in bodies.items():
        for m in methods:
            f = forces[m][n]
            fx, fy, fz = f.force_N
            mx, my, mz = f.moment_Nm
            print(f"  body {n} ({m}): force [{fx:.4g}, {fy:.4g}, {fz:.4g}] N, "
                  f"moment [{mx:.4g}, {my:.4g}, {mz:.4g}] N m")
        if "relative_difference" in entry:
            print(f"  body {n}: virtual-work vs mst force, relative difference "
                  f"{entry['relative_difference']:.3e}")
    for c in geo.coils:
        print(f"  coil {c.name}: {c.current_A:g} A, flux linkage "
              f"{out['coils'][c.name]['flux_linkage_Wb']:.6g} Wb, incremental inductance "
              f"{out['coils'][c.name]['inductance_H']:.6g} H")
    print(f"  energy {out['energy_J']:.6g} J, co-energy {out['coenergy_J']:.6g} J")
    return 0


def _relative_difference(value: np.ndarray, reference: np.ndarray) -> float:
    """|value - reference| / |reference| (0 when both are zero)."""
    scale = float(np.linalg.norm(reference))
    diff = float(np.linalg.norm(np.asarray(value) - np.asarray(reference)))
    return diff / scale if scale > 0 else diff


def _floats(text: str | None, option: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{option}: expected comma-separated numbers, found {text!r}") from None
    if len(values) < 2 or any(b <= a for a, b in zip(values, values[1:], strict=False)) \
            or values[0] < 0:
        raise ConfigError(f"{option}: expected at least two increasing values >= 0, found {text}")
    return values


def _table(args: argparse.Namespace) -> int:
    from .io import pad_from_rig_file
    from .tables import (
        DEFAULT_GRID,
        DEFAULT_MOMENT_GRID,
        MomentGrid,
        TableGrid,
        cached_map,
        cached_moment_map,
        write_moment_map,
        write_tables,
    )

    pad = pad_from_rig_file(args.config)
    ref = DEFAULT_GRID.reference_current_A if args.reference_current is None \
        else args.reference_current
    if ref <= 0:
        raise ConfigError(f"--reference-current: expected > 0, found {ref}")
    if args.jobs < 1:
        raise ConfigError(f"--jobs: expected at least 1, found {args.jobs}")
    gaps, currents = _floats(args.gaps, "--gaps"), _floats(args.currents, "--currents")
    if currents is not None and currents[0] != 0.0:
        raise ConfigError(f"--currents: expected the first current 0, found {currents[0]}")
    grid = TableGrid(gaps or DEFAULT_GRID.gaps_m, currents or DEFAULT_GRID.currents_A, ref)
    engine = {"jobs": args.jobs, "scheduler": args.scheduler}
    fmap = cached_map(pad, grid, **engine)
    fit = write_tables(fmap, args.out, ref)
    written = "inductance_table.csv, flux_force_map.npz/.csv, alpha_fit.json"
    if args.moments:
        mgrid = MomentGrid(gaps or DEFAULT_MOMENT_GRID.gaps_m,
                           currents or DEFAULT_MOMENT_GRID.currents_A)
        mmap = cached_moment_map(pad, mgrid, **engine)
        assert mmap is not None  # computed when not cached
        write_moment_map(mmap, args.out)
        written += f", moment_map.npz/.csv (key {mmap.meta.get('key')})"
    print(f"fem table: wrote {args.out}/{written} (flux map key {fmap.meta.get('key')})",
          file=sys.stderr)
    print(f"Eq 15 fit: alpha = {fit['alpha']:.3f}, l = {fit['l_m']:.4g} m, "
          f"L(0) = {fit['L0_H']:.4g} H, RMS relative residual {fit['rms_relative_residual']:.3f}")
    lk = fit["with_leakage"]
    print(f"Eq 15 + leakage inductance: alpha = {lk['alpha']:.3f}, l = {lk['l_m']:.4g} m, "
          f"L_leak = {lk['leakage_inductance_H']:.4g} H, RMS relative residual "
          f"{lk['rms_relative_residual']:.3f}")
    return 0
