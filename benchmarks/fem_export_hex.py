"""The project's hex mesh of the pad exported for NGSolve (``bench_fem.py --ngsolve-hex``).

One project solve per process (:func:`project_hex_solve`): the default pad at a size of
section 9 (``bench_fem.scaling_pad``), its figures (time, peak RSS, ψ, F_y by the surface and
the weighted-volume Maxwell stress) and then the mesh it solved, written to an .npz that
``ngsolve_pad.py --hex`` reads (:func:`export_hex`):

- ``nodes`` (n, 3) [m]; ``cells`` (ne, 8) node ids in netgen's hexahedron vertex order
  (bottom face (0,0,0) (1,0,0) (1,1,0) (0,1,0), then the top face the same way);
  ``cell_material`` (ne,) index into ``materials``;
- ``dirichlet_quads`` (nd, 4): the boundary faces where n × A = 0 (far boundary and
  flux_tangent planes); ``natural_quads``: the flux_normal planes' faces;
- per material ``nu_<name>`` (linear: ν [m/H]) or ``bh_b_<name>``, ``bh_h_<name>``: the
  project's B-H curve sampled (every interval of its table cut into ``BH_SUBDIVISIONS``, then
  its μ0 continuation), which NGSolve interpolates linearly;
- ``weight`` (n,): the pad's motion weights at the nodes (the ramp of the weighted-volume
  force, ``post.volume_force``);
- ``spec``: JSON of the coil (its turn density is evaluated by NGSolve from these numbers, as
  ``Coil.turn_density``), the current, the number of symmetry copies and the Newton tolerance.
"""
from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from magbrake_sim.errors import ModelError
from magbrake_sim.fem.mesh import HexMesh
from magbrake_sim.fem.post import maxwell_force, volume_force
from magbrake_sim.fem.problem import Solution
from magbrake_sim.fem.refine import node_weights
from magbrake_sim.fem.solver import DEFAULT_RTOL
from magbrake_sim.materials import MU0

# the project's local node a + 2 b + 4 c at reference corner (a, b, c), in netgen's order
NETGEN_HEX_ORDER = (0, 1, 3, 2, 4, 5, 7, 6)
BH_SUBDIVISIONS = 128  # linear pieces per interval of a B-H table (NGSolve's BSpline order 2)
BH_TOP_T = 10.0  # the sampled curve reaches this B [T] along its μ0 continuation


def boundary_quads(shape: tuple[int, int, int], node_id: Any, natural: set[tuple[int, int]]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The structured grid's boundary faces as (n, 4) node ids around each face: (Dirichlet,
    natural), ``natural`` the (axis, side) pairs of flux_normal planes (side 0 = low)."""
    dirichlet: list[np.ndarray] = []
    free: list[np.ndarray] = []
    for axis in range(3):
        t1, t2 = [a for a in range(3) if a != axis]
        for side in (0, 1):
            r = [np.arange(shape[0]), np.arange(shape[1]), np.arange(shape[2])]
            r[axis] = np.array([shape[axis] if side else 0])
            g = [m.ravel() for m in np.meshgrid(*r, indexing="ij")]
            corners = []
            for da, db in ((0, 0), (1, 0), (1, 1), (0, 1)):
                ijk = [g[0].copy(), g[1].copy(), g[2].copy()]
                ijk[t1] += da
                ijk[t2] += db
                corners.append(node_id(*ijk))
            quads = np.stack(corners, axis=1)
            (free if (axis, side) in natural else dirichlet).append(quads)
    empty = np.zeros((0, 4), dtype=np.int64)
    return (np.concatenate(dirichlet) if dirichlet else empty,
            np.concatenate(free) if free else empty)


def sampled_curve(bh: Any) -> tuple[np.ndarray, np.ndarray]:
    """(B [T], H [A/m]) of a project B-H curve at BH_SUBDIVISIONS points per table interval
    and along its continuation to BH_TOP_T (linear in B there: two points are exact)."""
    nb = np.asarray(bh.nodes_b, float)
    t = np.linspace(0.0, 1.0, BH_SUBDIVISIONS + 1)[:-1]
    b = np.concatenate([(nb[:-1, None] + t[None, :] * np.diff(nb)[:, None]).ravel(),
                        [nb[-1], BH_TOP_T]])
    return b, bh.evaluate(b)[0]


def export_hex(sol: Solution, current_A: float, path: str) -> None:
    """Write the mesh, materials, boundary faces, pad weights and coil of ``sol``'s problem
    (a structured :class:`mesh.HexMesh`) to ``path`` (.npz; module docstring)."""
    prob = sol.problem
    mesh, geo = prob.mesh, prob.geometry
    if not isinstance(mesh, HexMesh):
        raise ModelError("export_hex: a structured mesh only (no local refinement)")
    natural = {(s.axis, 0) for s in mesh.symmetry if s.kind == "flux_normal"}
    dirichlet, free = boundary_quads(mesh.shape, mesh.node_id, natural)
    arrays: dict[str, np.ndarray] = {
        "nodes": mesh.nodes, "cells": mesh.cell_nodes()[:, list(NETGEN_HEX_ORDER)],
        "cell_material": mesh.cell_material, "dirichlet_quads": dirichlet,
        "natural_quads": free, "weight": node_weights(mesh, geo, prob.body("pad"))}
    for name in mesh.materials:
        m = geo.materials[name]
        if m.kind == "nonlinear" and m.bh is not None:
            arrays[f"bh_b_{name}"], arrays[f"bh_h_{name}"] = sampled_curve(m.bh)
        else:
            arrays[f"nu_{name}"] = np.array(m.nu_reference)
    coil = geo.coils[0]
    spec = {"materials": mesh.materials, "current_A": current_A, "copies": prob.copies,
            "rtol": DEFAULT_RTOL, "mu0": MU0,
            "coil": {"uvw": list(coil.uvw), "inner": coil.inner, "outer": coil.outer,
                     "extent": list(coil.extent), "turns": coil.turns}}
    arrays["spec"] = np.array(json.dumps(spec))
    np.savez(path, **arrays)  # type: ignore[arg-type]


def project_hex_solve(size: str, backend: str, gap_m: float, current_A: float,
                      path: str | None) -> dict:
    """One nonlinear solve of the default pad at ``size`` (section 9's sizes) in this process:
    its figures and peak RSS (before anything else), then the mesh exported to ``path``."""
    from bench_fem import peak_rss_bytes, timed_scaling_solve

    prob, sol, figures = timed_scaling_solve(size, backend, gap_m, current_A)
    rss = peak_rss_bytes()
    out = {"code": "project", **figures,
           "psi_Wb": sol.flux_linkage_Wb("winding"),
           "mst_N": float(maxwell_force(sol, "pad").force_N[1]),
           "volume_N": float(volume_force(sol, "pad").force_N[1]),
           "energy_J": sol.energy_J(), "peak_rss_B": rss, "load": os.getloadavg()[0]}
    if path is not None:
        export_hex(sol, current_A, path)
    return out
