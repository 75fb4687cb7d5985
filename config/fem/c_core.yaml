# Explicit geometry file for `magbrake fem solve`: a C-core electromagnet over an iron bar.
# All lengths in metres, rail frame (x along the rail, y up, z = x cross y).
#   materials: name -> {kind: air | linear (mu_r) | nonlinear (bh_csv: H_A_per_m,B_T table)}
#   boxes:     axis-aligned boxes {name, lo, hi, material}; boxes of different materials
#              must not overlap
#   coils:     rectangular windings around axis x|y|z: inner and outer rectangle
#              [[u0, v0], [u1, v1]] in the transverse coordinates (axis z: (x, y); x: (y, z);
#              y: (z, x)), extent [w0, w1] along the axis, turns, current_A (positive:
#              counter-clockwise seen from +axis), body (the coil moves with it)
#   bodies:    force/moment wanted: boxes, enclosure (a box in air around the body whose
#              faces carry the Maxwell stress integral; optional: by default each face of the
#              body's bounds is moved out by half the clearance to the nearest other magnetic
#              box, other coil's winding or the far boundary, at most 10 % of the body's
#              largest extent), reference_point_m for moments (default: centre of its bounds)
#   domain:    far boundary (n x A = 0)
#   symmetry:  mirror planes {axis, value, kind: flux_normal | flux_tangent}; kind inferred
#              from the coils when omitted; the geometry must be symmetric
#   mesh:      min_size_m (cells at the faces of iron and windings [m]), max_size_m (largest
#              cells, far in the air [m]), growth_rate (size ratio of neighbouring cells),
#              min_cells_per_interval (at least this many cells between two neighbouring mesh
#              planes, e.g. across an air gap; default 1: 2 cells across a gap read the force
#              low, 4 or more resolve it), memory_fraction (share of the available memory the
#              solve may plan to use, default 0.5: a mesh whose estimate exceeds it is refused;
#              `magbrake fem solve FILE --mesh-only` prints cells, DOFs and the estimate).
#              Every key can be overridden on the command line: --min-size-m, --max-size-m,
#              --growth-rate, --min-cells-per-interval, --memory-fraction.
#              refine: [{lo: [x0, y0, z0], hi: [x1, y1, z1], levels: 1}]: the cells overlapping
#              each box [m] split into 8, levels times (1-4), hanging nodes constrained
#              (`fem solve --refine=X0,Y0,Z0,X1,Y1,Z1[:LEVELS]` on the command line)
name: c_core
materials:
  iron: {kind: nonlinear, bh_csv: bh_m19_silicon_steel.csv}
  bar_iron: {kind: linear, mu_r: 2000}
boxes:
  - {name: leg_neg,  lo: [-0.05, 0.002, -0.04], hi: [0.05, 0.05, -0.02], material: iron}
  - {name: leg_pos,  lo: [-0.05, 0.002,  0.02], hi: [0.05, 0.05,  0.04], material: iron}
  - {name: back,     lo: [-0.05, 0.05,  -0.04], hi: [0.05, 0.07,  0.04], material: iron}
  - {name: bar,      lo: [-0.08, -0.03, -0.05], hi: [0.08, 0.0,   0.05], material: bar_iron}
coils:
  - name: winding
    axis: z
    inner: [[-0.052, 0.048], [0.052, 0.072]]
    outer: [[-0.062, 0.038], [0.062, 0.082]]
    extent: [-0.018, 0.018]
    turns: 100
    current_A: 10.0
    body: magnet
bodies:
  - name: magnet
    boxes: [leg_neg, leg_pos, back]
    enclosure: {lo: [-0.066, 0.001, -0.044], hi: [0.066, 0.086, 0.044]}
    reference_point_m: [0.0, 0.002, 0.0]
  - name: bar
    boxes: [bar]
    enclosure: {lo: [-0.084, -0.034, -0.054], hi: [0.084, 0.001, 0.054]}
domain: {lo: [-0.16, -0.11, -0.13], hi: [0.16, 0.17, 0.13]}
symmetry:
  - {axis: x}
  - {axis: z}
mesh: {min_size_m: 0.004, max_size_m: 0.03, growth_rate: 1.6}
