"""NGSolve solving the pad that ``bench_fem.py --ngsolve`` exports (run by NGSolve's own
interpreter, not the project's: NGSolve is not a project dependency).

    /tmp/ngs/bin/python benchmarks/ngsolve_pad.py PAD.json MAXH_M FINE_H_M ORDER [GAP_H_M]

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
import resource
import sys
import time

import ngsolve as ngs  # type: ignore[import-not-found]
from netgen.occ import Box, Glue, OCCGeometry, Pnt  # type: ignore[import-not-found]

MU0 = 4e-7 * 3.141592653589793


def _max(a, b):
    return ngs.IfPos(a - b, a, b)


def main() -> None:
    spec = json.load(open(sys.argv[1]))
    maxh, fine, order = float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    gap_h = float(sys.argv[5]) if len(sys.argv) > 5 else fine / 2
    ngs.SetNumThreads(1)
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

    x, y, z = ngs.x, ngs.y, ngs.z
    coil = spec["coil"]
    u, v, w = coil["uvw"]
    (iu0, iv0), (iu1, iv1) = coil["inner"]
    (ou0, ov0), (ou1, ov1) = coil["outer"]
    xyz = (x, y, z)
    pu, pv, pw = xyz[u], xyz[v], xyz[w]
    depth = _max(_max((iu0 - pu) / (iu0 - ou0), (pu - iu1) / (ou1 - iu1)),
                 _max((iv0 - pv) / (iv0 - ov0), (pv - iv1) / (ov1 - iv1)))
    w0, w1 = coil["extent"]
    height = w1 - w0
    ramp = ngs.IfPos(depth - 1.0, 0.0, ngs.IfPos(depth, 1.0 - depth, 1.0))
    inside = ngs.IfPos(pw - w0, 1.0, 0.0) * ngs.IfPos(w1 - pw, 1.0, 0.0)
    tau_w = coil["turns"] / height * ramp * inside
    tau = ngs.CoefficientFunction(tuple(tau_w if d == w else 0.0 for d in range(3)))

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
