"""``magbrake fem solve GEOMETRY.yaml`` and ``magbrake fem table --config RIG --out DIR``."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    fem = subparsers.add_parser("fem", help="3D magnetostatic FEM of the pad (complete model)")
    sub = fem.add_subparsers(dest="fem_command", metavar="FEM_COMMAND")
    fem.set_defaults(func=lambda args: (fem.print_help(), 2)[1])

    solve = sub.add_parser("solve", help="solve one geometry file and print forces and fluxes")
    solve.add_argument("geometry", type=Path, help="geometry YAML (see config/fem/pad.yaml)")
    solve.add_argument("--current", type=float, default=None,
                       help="current of every coil [A] (default: each coil's current_A)")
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
    table.set_defaults(func=_table)


def _solve(args: argparse.Namespace) -> int:
    from .io import load_geometry_file
    from .post import body_forces
    from .problem import MagnetostaticProblem

    spec = load_geometry_file(args.geometry)
    geo = spec.geometry
    if args.current is not None:
        geo = geo.with_currents({c.name: args.current for c in geo.coils})
    t0 = time.perf_counter()
    prob = MagnetostaticProblem(geo, spec.controls,
                                backend=str(spec.solver.get("backend", "superlu")))
    sol = prob.solve(rtol=float(spec.solver.get("rtol", 2.5e-6)),
                     max_iterations=int(spec.solver.get("max_iterations", 30)))
    forces = body_forces(sol)
    L = sol.incremental_inductance_H()
    elapsed = time.perf_counter() - t0
    out: dict[str, Any] = {
        "bodies": {n: {"force_N": f.force_N.tolist(), "moment_Nm": f.moment_Nm.tolist()}
                   for n, f in forces.items()},
        "coils": {c.name: {"flux_linkage_Wb": sol.flux_linkage_Wb(c.name),
                           "inductance_H": L[c.name][c.name], "current_A": c.current_A}
                  for c in geo.coils},
        "dofs": prob.dofs, "cells": prob.mesh.n_cells,
        "newton_iterations": sol.newton.iterations,
        "newton_residuals": sol.newton.residuals,
        "energy_J": sol.energy_J(), "coenergy_J": sol.coenergy_J(),
        "solve_time_s": elapsed,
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
          f"{', '.join(f'{r:.2e}' for r in sol.newton.residuals)}, {elapsed:.2f} s")
    for n, f in forces.items():
        fx, fy, fz = f.force_N
        mx, my, mz = f.moment_Nm
        print(f"  body {n}: force [{fx:.4g}, {fy:.4g}, {fz:.4g}] N, "
              f"moment [{mx:.4g}, {my:.4g}, {mz:.4g}] N m")
    for c in geo.coils:
        print(f"  coil {c.name}: {c.current_A:g} A, flux linkage "
              f"{out['coils'][c.name]['flux_linkage_Wb']:.6g} Wb, incremental inductance "
              f"{out['coils'][c.name]['inductance_H']:.6g} H")
    print(f"  energy {out['energy_J']:.6g} J, co-energy {out['coenergy_J']:.6g} J")
    return 0


def _table(args: argparse.Namespace) -> int:
    from .io import pad_from_rig_file
    from .tables import DEFAULT_GRID, TableGrid, cached_map, write_tables

    pad = pad_from_rig_file(args.config)
    ref = DEFAULT_GRID.reference_current_A if args.reference_current is None \
        else args.reference_current
    if ref <= 0:
        raise ConfigError(f"--reference-current: expected > 0, found {ref}")
    grid = TableGrid(DEFAULT_GRID.gaps_m, DEFAULT_GRID.currents_A, ref)
    fmap = cached_map(pad, grid)
    fit = write_tables(fmap, args.out, ref)
    print(f"fem table: wrote {args.out}/inductance_table.csv, flux_force_map.npz/.csv, "
          f"alpha_fit.json (key {fmap.meta.get('key')})", file=sys.stderr)
    print(f"Eq 15 fit: alpha = {fit['alpha']:.3f}, l = {fit['l_m']:.4g} m, "
          f"L(0) = {fit['L0_H']:.4g} H, RMS relative residual {fit['rms_relative_residual']:.3f}")
    lk = fit["with_leakage"]
    print(f"Eq 15 + leakage inductance: alpha = {lk['alpha']:.3f}, l = {lk['l_m']:.4g} m, "
          f"L_leak = {lk['leakage_inductance_H']:.4g} H, RMS relative residual "
          f"{lk['rms_relative_residual']:.3f}")
    return 0
