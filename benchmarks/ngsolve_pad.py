"""NGSolve solving the pad that ``bench_fem.py --ngsolve`` or ``--ngsolve-hex`` exports (run by
NGSolve's own interpreter, not the project's: NGSolve is not a project dependency).

    /tmp/ngs/bin/python benchmarks/ngsolve_pad.py PAD.json MAXH_M FINE_H_M ORDER [GAP_H_M]
    /tmp/ngs/bin/python benchmarks/ngsolve_pad.py --hex MESH.npz direct|cg

``--hex``: the project's own hexahedral mesh (``fem_export_hex.py``), lowest-order edge
elements (``HCurl(order=0)`` on hexahedra: Nédélec's first kind, as the project's), the
project's 2x2x2 Gauss rule, its B-H curves sampled, its turn density at the same points and
its pad weights as the ramp of the weighted-volume force: the same discrete problem, so ψ and
F_y must agree with the project's to the Newton tolerance (and the B-H sampling). Newton on
the energy with a backtracking line search to the project's tolerance (residual over the
source's norm); the kernel regularised by ``HEX_REGULARISATION`` ν0 ∫ A · A; each step by
sparse Cholesky (``direct``) or CG with an auxiliary-space preconditioner
(:class:`_AuxiliarySpace`, built here: NGSolve's own ``hcurlamg`` crashes on this hexahedral
mesh) to relative residual ``CG_RTOL`` (``cg``). Prints one JSON line.

Tetrahedra (the other form):

The same quarter model: boxes of iron (nonlinear, the project's B-H curves sampled), the
winding's source i τ (the project's turn density, curl τ = J / i), n × A = 0 on the far
boundary and the flux_tangent plane, natural on the flux_normal plane. Edge elements of
``ORDER`` on tetrahedra (FINE_H_M in the iron, the winding and the pad's enclosure, GAP_H_M
(default half of FINE_H_M) in the air gap under the pad, MAXH_M elsewhere); Newton on the
energy (line search) with sparse Cholesky, one thread. Force: the weighted-volume Maxwell
stress with a ramp from 1 on the pad's enclosure to 0 one element outside it; ψ = ∫ B · τ dV.
Prints one JSON line.
"""
from __future__ import annotations

import json
import os
import resource
import sys
import time

import ngsolve as ngs  # type: ignore[import-not-found]
from netgen.occ import Box, Glue, OCCGeometry, Pnt  # type: ignore[import-not-found]

MU0 = 4e-7 * 3.141592653589793


def _max(a, b):
    return ngs.IfPos(a - b, a, b)


HEX_REGULARISATION = 1e-6  # ε of ε ν0 ∫ A·A [1/m²]: makes the ungauged curl-curl matrix SPD
CG_RTOL = 1e-3  # relative residual of each Newton step's CG solve (the project's iterative one)
ARMIJO_C = 1e-4
MAX_HALVINGS = 12


def _vm_hwm_bytes() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return -1


def hex_mesh(data) -> "ngs.Mesh":
    """The project's hex mesh as a netgen mesh: one region per material, boundary regions
    ``dirichlet`` and ``natural``."""
    import numpy as np
    from netgen.meshing import Mesh as NGMesh  # type: ignore[import-not-found]

    spec = json.loads(str(data["spec"]))
    m = NGMesh(dim=3)
    m.AddPoints(np.ascontiguousarray(data["nodes"], dtype=float))
    cells, mat = data["cells"], data["cell_material"]
    for k, name in enumerate(spec["materials"]):
        sel = cells[mat == k]
        if len(sel):
            index = m.AddRegion(name, dim=3)
            m.AddElements(dim=3, index=index, data=np.ascontiguousarray(sel, dtype=np.int32),
                          base=0)
    for name in ("dirichlet", "natural"):
        quads = data[f"{name}_quads"]
        if len(quads):
            index = m.AddRegion(name, dim=2)
            m.AddElements(dim=2, index=index, data=np.ascontiguousarray(quads, dtype=np.int32),
                          base=0)
    return ngs.Mesh(m)


def _turn_density(coil) -> "ngs.CoefficientFunction":
    """τ of ``Coil.turn_density``: N/h in the hole, falling linearly across the winding."""
    xyz = (ngs.x, ngs.y, ngs.z)
    u, v, w = coil["uvw"]
    (iu0, iv0), (iu1, iv1) = coil["inner"]
    (ou0, ov0), (ou1, ov1) = coil["outer"]
    pu, pv, pw = xyz[u], xyz[v], xyz[w]
    depth = _max(_max((iu0 - pu) / (iu0 - ou0), (pu - iu1) / (ou1 - iu1)),
                 _max((iv0 - pv) / (iv0 - ov0), (pv - iv1) / (ov1 - iv1)))
    w0, w1 = coil["extent"]
    ramp = ngs.IfPos(depth - 1.0, 0.0, ngs.IfPos(depth, 1.0 - depth, 1.0))
    inside = ngs.IfPos(pw - w0, 1.0, 0.0) * ngs.IfPos(w1 - pw, 1.0, 0.0)
    tau_w = coil["turns"] / (w1 - w0) * ramp * inside
    return ngs.CoefficientFunction(tuple(tau_w if d == w else 0.0 for d in range(3)))


class _AuxiliarySpace:
    """Hiptmair-Xu preconditioner of the H(curl) tangent (additive): Jacobi on the edges, plus
    the gradients of nodal H1 functions and the edge interpolants of each Cartesian component
    of nodal H1 vector fields, each auxiliary Laplacian by NGSolve's H1 AMG (``h1amg``): the
    gradients' with the regularisation's coefficient, the vector fields' with the secant ν of
    the state ``update`` is given."""

    def __init__(self, fes, mesh, eps_nu0: float, nu_secant, rule) -> None:
        import numpy as np

        h1 = ngs.H1(mesh, order=1, dirichlet="dirichlet")
        u, v = h1.TnT()
        dx = ngs.dx(intrules=rule)
        self.fes = fes
        # lowest order: edge dof = ∫ A · t ds along its edge, from lower to higher vertex
        ends = np.array([e.vertices for e in mesh.edges], dtype=object)
        lo = np.array([min(p.nr for p in e) for e in ends])
        hi = np.array([max(p.nr for p in e) for e in ends])
        keep = np.array(list(fes.FreeDofs()), dtype=bool)  # rows of Dirichlet edges out
        rows = np.nonzero(keep)[0]
        lo_r, hi_r = lo[keep], hi[keep]
        n_e, n_v = fes.ndof, h1.ndof
        r2 = np.concatenate([rows, rows])
        c2 = np.concatenate([lo_r, hi_r])

        def sparse(values):
            return ngs.la.SparseMatrixd.CreateFromCOO(r2, c2, values, n_e, n_v)

        self.gradient = sparse(np.concatenate([-np.ones(rows.size), np.ones(rows.size)]))
        pts = np.array([p.point for p in mesh.vertices])
        d = pts[hi_r] - pts[lo_r]
        self.components = [sparse(np.concatenate([0.5 * d[:, k], 0.5 * d[:, k]]))
                           for k in range(3)]
        self.a_grad = ngs.BilinearForm(eps_nu0 * ngs.grad(u) * ngs.grad(v) * dx)
        self.p_grad = ngs.Preconditioner(self.a_grad, "h1amg")
        self.a_grad.Assemble()
        self.a_vec = ngs.BilinearForm(nu_secant * ngs.grad(u) * ngs.grad(v) * dx
                                      + eps_nu0 * u * v * dx)
        self.p_vec = ngs.Preconditioner(self.a_vec, "h1amg")

    def update(self, tangent) -> "ngs.BaseMatrix":
        """The preconditioner of ``tangent`` (assembled at the state the secant ν reads)."""
        self.a_vec.Assemble()
        op = tangent.CreateSmoother(self.fes.FreeDofs())
        op = op + self.gradient @ self.p_grad.mat @ self.gradient.T
        for P in self.components:
            op = op + P @ self.p_vec.mat @ P.T
        return op


def solve_hex(path: str, solver: str) -> dict:
    """Newton on the energy over the project's mesh (module docstring); the figures."""
    import numpy as np

    t0, c0 = time.perf_counter(), time.process_time()
    data = np.load(path)
    spec = json.loads(str(data["spec"]))
    mesh = hex_mesh(data)
    rule = {ngs.HEX: ngs.IntegrationRule(ngs.HEX, 3)}  # 2x2x2 Gauss, the project's
    dx = ngs.dx(intrules=rule)
    fes = ngs.HCurl(mesh, order=0, dirichlet="dirichlet")
    A = fes.TrialFunction()
    B = ngs.curl(A)
    nu0 = 1.0 / spec["mu0"]
    tau = _turn_density(spec["coil"])
    a = ngs.BilinearForm(fes, symmetric=True)
    gfa = ngs.GridFunction(fes)
    b_state = ngs.sqrt(1e-12 + ngs.curl(gfa) * ngs.curl(gfa))
    secant = {}  # ν = H(|B|)/|B| of the state gfa, per material
    for name in spec["materials"]:
        region = ngs.dx(definedon=mesh.Materials(name), intrules=rule)
        if f"nu_{name}" in data:
            nu = float(data[f"nu_{name}"])
            a += ngs.Variation(0.5 * nu * B * B * region)
            secant[name] = ngs.CF(nu)
        else:
            curve = ngs.BSpline(2, [0.0] + list(data[f"bh_b_{name}"]),
                                list(data[f"bh_h_{name}"]))
            dens = curve.Integrate()
            a += ngs.Variation(dens(ngs.sqrt(1e-12 + B * B)) * region)
            secant[name] = curve(b_state) / b_state
    a += ngs.Variation(HEX_REGULARISATION * nu0 * 0.5 * A * A * dx)
    a += ngs.Variation(-spec["current_A"] * tau * B * dx)
    free = fes.FreeDofs()
    mask = np.array(list(free), dtype=bool)
    aux = _AuxiliarySpace(fes, mesh, HEX_REGULARISATION * nu0, mesh.MaterialCF(secant), rule) \
        if solver == "cg" else None
    t_setup, c_setup = time.perf_counter() - t0, time.process_time() - c0

    t0, c0 = time.perf_counter(), time.process_time()
    x = gfa.vec  # the state the secant ν of the auxiliary space reads
    res, du, trial = (gfa.vec.CreateVector() for _ in range(3))
    x[:] = 0.0

    def gradient(vec) -> float:
        a.Apply(vec, res)
        return float(np.linalg.norm(res.FV().NumPy()[mask]))

    f_norm = gradient(x)  # at A = 0 the energy's gradient is the source's
    history = [1.0]
    energy = a.Energy(x)
    steps, cg_its = 0, []
    while history[-1] > spec["rtol"] and steps < 50:
        a.AssembleLinearization(x)
        steps += 1
        if aux is not None:
            inv = ngs.solvers.CGSolver(a.mat, aux.update(a.mat), tol=CG_RTOL, maxiter=1000)
            du.data = inv * res
            cg_its.append(inv.iterations)
        else:
            du.data = a.mat.Inverse(free, inverse="sparsecholesky") * res
        slope = -float(ngs.InnerProduct(res, du))
        t = 1.0
        for _ in range(MAX_HALVINGS):
            trial.data = x - t * du
            e_new = a.Energy(trial)
            if e_new <= energy + ARMIJO_C * t * slope or \
                    abs(e_new - energy) <= 1e-12 * abs(energy):
                break
            t *= 0.5
        x.data = trial
        energy = e_new
        history.append(gradient(x) / f_norm)
    t_solve, c_solve = time.perf_counter() - t0, time.process_time() - c0
    rss = _vm_hwm_bytes()

    Bg = ngs.curl(gfa)
    copies = spec["copies"]
    psi = ngs.Integrate(Bg * tau * dx, mesh) * copies
    g = ngs.GridFunction(ngs.H1(mesh, order=1))
    g.vec.FV().NumPy()[:] = data["weight"]
    T = nu0 * (ngs.OuterProduct(Bg, Bg) - 0.5 * (Bg * Bg) * ngs.Id(3))
    force_y = ngs.Integrate(-(T * ngs.grad(g))[1] * dx, mesh)
    return {"code": "ngsolve", "solver": solver, "cells": mesh.ne,
            "unknowns": int(sum(free)), "setup_s": t_setup, "setup_cpu_s": c_setup,
            "solve_s": t_solve, "solve_cpu_s": c_solve, "newton": steps,
            "cg_its": cg_its, "residuals": history, "psi_Wb": float(psi),
            "volume_N": float(force_y) * copies, "peak_rss_B": rss,
            "load": os.getloadavg()[0]}


def main() -> None:
    ngs.SetNumThreads(1)
    if sys.argv[1] == "--hex":
        print(json.dumps(solve_hex(sys.argv[2], sys.argv[3])))
        return
    spec = json.load(open(sys.argv[1]))
    maxh, fine, order = float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    gap_h = float(sys.argv[5]) if len(sys.argv) > 5 else fine / 2
    lo, hi = spec["domain"]
    outer = Box(Pnt(*lo), Pnt(*hi))

    def box(corners, material):
        s = Box(Pnt(*corners[0]), Pnt(*corners[1])) * outer  # the modelled part only
        s.mat(material)
        s.maxh = fine
        return s

    iron = [box((b["lo"], b["hi"]), b["material"]) for b in spec["boxes"]]
    winding = box(spec["winding_outer"], "winding") - box(spec["winding_inner"], "x")
    winding.mat("winding")
    winding.maxh = fine
    pad_iron = [s for s, b in zip(iron, spec["boxes"], strict=True) if b["body"] == "pad"]
    enclosure = box(spec["pad_enclosure_box"], "pad_air") - sum(pad_iron[1:], pad_iron[0]) \
        - winding
    enclosure.mat("pad_air")
    enclosure.maxh = fine
    gap = box(spec["gap_box"], "gap_air")  # the air between the pad's faces and the rail
    gap.maxh = gap_h
    parts = [enclosure, winding, gap, *iron]
    air = outer - sum(parts[1:], parts[0])
    air.mat("air")
    shape = Glue([air, *parts])
    # boundary names by position (faces of every part that lie on the domain's boundary)
    kinds = {p["axis"]: p["kind"] for p in spec["symmetry"]}
    for f in shape.faces:
        c = (f.center.x, f.center.y, f.center.z)
        for ax in range(3):
            if abs(c[ax] - lo[ax]) < 1e-9 and ax in kinds:
                f.name = "sym_tangent" if kinds[ax] == "flux_tangent" else "sym_normal"
            elif abs(c[ax] - lo[ax]) < 1e-9 or abs(c[ax] - hi[ax]) < 1e-9:
                f.name = "outer"
    t0 = time.perf_counter()
    mesh = ngs.Mesh(OCCGeometry(shape).GenerateMesh(maxh=maxh))
    t_mesh = time.perf_counter() - t0
    mesh.Curve(1)

    tau = _turn_density(spec["coil"])

    dirichlet = "outer|sym_tangent"
    fes = ngs.HCurl(mesh, order=order, dirichlet=dirichlet, nograds=True)
    A = fes.TrialFunction()
    gfa = ngs.GridFunction(fes)
    nu0 = 1.0 / MU0
    current = spec["current_A"]
    a = ngs.BilinearForm(fes, symmetric=True)
    B = ngs.curl(A)
    energy_air = 0.5 * nu0 * B * B
    iron = []
    for name, table in spec["bh"].items():
        curve = ngs.BSpline(2, [0.0] + list(table["b"]), list(table["h"]))
        dens = curve.Integrate()
        a += ngs.Variation(dens(ngs.sqrt(1e-12 + B * B)) * ngs.dx(name))
        iron.append(name)
    air = "|".join(m for m in mesh.GetMaterials() if m not in iron)
    a += ngs.Variation(energy_air * ngs.dx(air))
    a += ngs.Variation(1e-4 * nu0 * 0.5 * A * A * ngs.dx)  # regularisation of the kernel
    a += ngs.Variation(-current * tau * B * ngs.dx(bonus_intorder=2))
    t0 = time.perf_counter()
    c0 = time.process_time()
    its = ngs.solvers.NewtonMinimization(a, gfa, freedofs=fes.FreeDofs(), maxit=50,
                                         maxerr=1e-7, inverse="sparsecholesky",
                                         linesearch=True, printing=False)
    t_solve, c_solve = time.perf_counter() - t0, time.process_time() - c0

    Bg = ngs.curl(gfa)
    copies = 2 ** len(spec["symmetry"])
    psi = ngs.Integrate(Bg * tau, mesh, order=2 * order + 2) * copies
    phi = ngs.GridFunction(ngs.H1(mesh, order=1))
    phi.Set(1.0, definedon=mesh.Materials("pad_air|winding|" + "|".join(
        sorted({b["material"] for b in spec["boxes"] if b["body"] == "pad"}))))
    T = nu0 * (ngs.OuterProduct(Bg, Bg) - 0.5 * (Bg * Bg) * ngs.Id(3))
    force = -ngs.Integrate(T * ngs.grad(phi), mesh.Materials("air|gap_air"), order=2 * order)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"maxh_m": maxh, "fine_h_m": fine, "gap_h_m": gap_h, "order": order,
                      "elements": mesh.ne,
                      "dofs": int(sum(fes.FreeDofs())), "newton": its[1], "mesh_s": t_mesh,
                      "solve_s": t_solve, "solve_cpu_s": c_solve,
                      "force_N": [float(f) * copies for f in force], "psi_Wb": psi,
                      "peak_rss_B": rss}))


if __name__ == "__main__":
    main()
