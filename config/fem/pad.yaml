# Parametric geometry of the rig's pad for `magbrake fem solve` / `magbrake fem table --config`.
# Every key of magbrake_sim.fem.pad.PadGeometry may be given (SI units); the rest default.
# Pad: two pole shoes 123.3 mm (x, along the rail) x 30 mm (z): 0.0037 m2 each (Table 2's A_g),
# 12 mm slot, 45 mm high, 25 mm yoke; 95-turn winding around the yoke (axis z), 12 mm build.
# Rail: simplified UIC 60, head 72 x 51 mm (flat top, no crown radii), web 16.5 x 60 mm, no
# foot, 300 mm long. Pad iron M-19 (3 % Si), rail 1018 steel (B-H tables in ../shared/data).
# Symmetry: quarter model (x = 0: B tangent to the plane; z = 0: B normal to it).
pad:
  gap_m: 0.001          # magnetic air gap between pad face and rail head [m], >= contact_gap_m
                        # (0.1 mm; smaller values are raised to it, with a warning); the
                        # simulation's mechanical gap y is the air gap contact_gap_m + max(y, 0)
  current_A: 5.0        # winding current [A] (overridden by --current)
  symmetry: quarter     # quarter | half | full
  min_size_m: 0.004     # mesh: smallest cells at the faces of iron and winding [m]
  max_size_m: 0.04      # mesh: largest cells, far in the air [m]
  growth_rate: 1.6      # mesh: size ratio of neighbouring cells
solver:
  backend: superlu      # superlu (nested dissection ordering) | pardiso (if installed)
  rtol: 2.5e-6          # Newton relative residual (Table 1)
  max_iterations: 30
