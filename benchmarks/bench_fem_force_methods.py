"""Force evaluation on the default pad: the surface Maxwell stress (mst) against the
weighted-volume Maxwell stress (volume) under mesh refinement; prints the tables kept in
benchmarks/results_fem.md.

    python benchmarks/bench_fem_force_methods.py [--gaps 0.0001 0.003] [--current 5]
        [--meshes 0.004:1 0.003:1 0.002:1 0.0015:1 0.001:1]

The pad of config/fem/pad.yaml (quarter model, nonlinear B-H) at each magnetic air gap, on
meshes MIN_SIZE_M:MIN_CELLS_PER_INTERVAL[:MAX_SIZE_M:GROWTH_RATE] (default largest cell and
growth rate 0.04 and 1.6; the pad's default mesh is 0.004:1, the in-loop `fem` model's
0.01:1:0.06:3): a smaller smallest cell refines near the iron and winding faces, more cells
per interval refine everywhere between mesh planes, the air gap included.
For each mesh: DOFs, the pad's F_y by both methods, each method's deviation from its own value
on the last (finest) mesh, and the change from the previous mesh.
Benchmarks only: nothing here is asserted by the tests.
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace
from typing import Any

from magbrake_sim.fem import MagnetostaticProblem, PadGeometry, pad_geometry
from magbrake_sim.fem.post import maxwell_force, volume_force


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gaps", type=float, nargs="+", default=[0.0001, 0.003])
    ap.add_argument("--current", type=float, default=5.0)
    ap.add_argument("--meshes", nargs="+", default=["0.004:1", "0.003:1", "0.002:1",
                                                    "0.0015:1", "0.001:1"],
                    help="MIN_SIZE_M:MIN_CELLS_PER_INTERVAL[:MAX_SIZE_M:GROWTH_RATE] per "
                         "mesh, coarse to fine")
    args = ap.parse_args()
    for gap in args.gaps:
        rows = []
        for spec in args.meshes:
            parts = spec.split(":")
            h, k = float(parts[0]), int(parts[1])
            extra: dict[str, Any] = dict(max_size_m=float(parts[2]),
                                         growth_rate=float(parts[3])) if len(parts) == 4 else {}
            pad = PadGeometry(min_size_m=h, **extra)
            controls = replace(pad.mesh_controls(), min_cells_per_interval=k)
            t0 = time.perf_counter()
            prob = MagnetostaticProblem(pad_geometry(pad, gap), controls)
            sol = prob.solve({"winding": args.current})
            t1 = time.perf_counter()
            mst = maxwell_force(sol, "pad").force_N[1]
            t2 = time.perf_counter()
            vol = volume_force(sol, "pad").force_N[1]
            t3 = time.perf_counter()
            rows.append((spec, prob.dofs, mst, vol, t1 - t0, t2 - t1, t3 - t2))
            print(f"# gap {gap} m, mesh {spec}: {prob.dofs} DOFs, mst {mst:.2f} N, volume "
                  f"{vol:.2f} N, solve {t1 - t0:.1f} s", flush=True)
        fm, fv = rows[-1][2], rows[-1][3]
        print(f"\nPad at air gap {gap * 1e3:g} mm, {args.current:g} A (F_y [N]; deviations from "
              f"each method's finest-mesh value, and the change from the previous mesh)\n")
        print("| min_size_m:min_cells | DOFs | mst F_y | volume F_y | mst − finest | "
              "volume − finest | mst change | volume change | solve s | mst s | volume s |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        prev = None
        for h, dofs, m, v, ts, tm, tv in rows:
            dm = f"{(m - prev[0]) / abs(prev[0]) * 100:+.2f} %" if prev else ""
            dv = f"{(v - prev[1]) / abs(prev[1]) * 100:+.2f} %" if prev else ""
            print(f"| {h} | {dofs} | {m:.5g} | {v:.5g} | {(m - fm) / abs(fm) * 100:+.2f} % | "
                  f"{(v - fv) / abs(fv) * 100:+.2f} % | {dm} | {dv} | {ts:.1f} | {tm:.3f} | "
                  f"{tv:.3f} |")
            prev = (m, v)
        print(f"\nfinest mesh: volume vs mst {(fv - fm) / abs(fm) * 100:+.2f} %\n", flush=True)


if __name__ == "__main__":
    main()
