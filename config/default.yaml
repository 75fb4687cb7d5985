# magbrake default rig: the reference rig of the paper (10 pads in parallel behind an
# ammeter, 24 V supply) with a self-consistent electromagnetic model.
#
# Provenance of the values:
#   [paper]   Table 2 of the reference paper
#   [derived] derived here, reason given
#   [assumed] a plausible value the paper does not give
# The paper's Table 2 is not self-consistent (see ../shared/notes/physics.md): its 1.2 H pad
# inductance needs μr ≈ 11 000, and Eq 15 with α > 1 holds nothing at contact. This default
# therefore derives the pad's electromagnetics from its geometry and materials instead of
# stating them: model `flux_map`, the flux linkage ψ(i, y) and force F_y(i, y) of the complete
# 3D nonlinear FEM model (M-19 pad iron, 1018 steel rail head, 95 turns of Table 2) on a grid
# of 11 currents × 13 gaps, interpolated through one co-energy spline so that force and flux
# linkage stay energy-consistent (Section 3.2.2's idea, keeping saturation). At the steady
# 4.17 A per pad it gives ≈ 4.9 kN of holding force per pad and a secant inductance of
# ≈ 0.12 H at contact, 9 mH of leakage far from the rail.
# The maps depend only on the pad's geometry, materials and mesh controls (electromagnetic.fem.pad
# below, the turns and the pole sizes): they are cached by a hash of these (and the grid) and
# the maps of this pad ship with the package (src/magbrake_sim/data/fem_flux_map_<hash>.npz),
# so the default starts at once. Changing any of those values recomputes the maps on first use
# (≈ 13 min on 2 cores, progress on stderr; then cached in ~/.cache/magbrake/fem).
# `--model magnetic_circuit` gives the saturating magnetic equivalent circuit of the same pad
# (≈ 5.4 kN per pad); the paper-literal preset is config/paper_table2.yaml.
name: default
description: reference rig, 10 pads, self-consistent FEM-derived flux maps

pads:
  count: 10                      # [paper] ten polar expansions
  defaults:
    resistance_ohm: 4.5          # [paper] at 20 °C
    turns: 95                    # [paper]
    air_gap_area_m2: 0.0037      # [paper] one pole face
    magnetic_path_length_m: 0.385  # [paper]
    mass_kg: 30.0                # [assumed] pad with its winding
    inertia_kg_m2: [0.05, 0.08, 0.05]   # [assumed] principal, about the CoM
    centre_of_mass_m: [0.0, 0.06, 0.0]  # [assumed] 60 mm above the face centre
    face_length_m: 0.1233        # [derived] A_g / pole width (30 mm)
    face_width_m: 0.072          # [paper] the UIC 60 rail head width
    thermal:
      enabled: true              # [derived] the paper attributes the current's slow fall to heating
      heat_capacity_J_per_K: 2000.0      # [assumed] ≈ 5 kg of copper
      thermal_resistance_K_per_W: 0.5    # [assumed]
  overrides: []                  # per-pad changes, e.g. [{pad: 3, resistance_ohm: 5.0}]

circuit:
  topology: parallel             # [paper]
  ammeter_resistance_ohm: 0.125  # [paper]
  supply_resistance_ohm: 0.0     # [paper: not given]
  mutual_inductance_H: 0.0       # [paper: future work]

supply:
  profile: constant              # constant, steps, ramp or csv (magbrake_sim/circuit.py)
  voltage_V: 24.0                # [paper]

electromagnetic:
  model: flux_map                  # [derived] FEM maps of this pad (see the header)
  literature:
    relative_permeability: 100.0   # [paper]
  lumped:
    relative_permeability: 100.0   # [paper]
    alpha: 3.5                     # [paper] 3.4-3.6
    dispersed_gap_m: 0.35          # [paper] y2
  table:
    file: default_inductance_table.csv   # [derived] L(y) = ψ/i of the magnetic circuit at 4.17 A
  # Shared by the magnetic circuit and the FEM pad: pole_length_m, pole_width_m and
  # pole_offset_m (the FEM slot width is 2 (pole_offset - pole_width / 2) = 12 mm).
  magnetic_circuit:
    residual_gap_m: 2.0e-5         # [assumed] roughness and paint at contact
    pole_length_m: 0.1233          # [derived] pole face = A_g
    pole_width_m: 0.030            # [assumed] two poles across the 72 mm head
    pole_offset_m: 0.021           # [assumed]
    fringing_factor: 1.0           # [assumed] A_eff = (a + k g)(b + k g)
    core_length_m: 0.385           # [paper] l
    core_area_m2: 0.0037           # [paper] A_g
    rail_length_m: 0.06            # [assumed] across the head between the poles
    rail_area_m2: 0.0037           # [assumed]
    leakage_permeance_H: 1.5e-6    # [assumed] gives L(0.35 m) ≈ 14 mH
    core_bh_file: package:bh_m19_silicon_steel.csv  # 3 % Si steel, as the paper's Fig. 8
    rail_bh_file: package:bh_1018_carbon_steel.csv  # stand-in for rail steel
    # [derived] beyond the tables: mu0 = B_n + mu0 (H - H_n) from the last point (the bundled
    # tables end in saturation, at 2.3 / 2.43 T); saturation = B = mu0 H + B_s, which needs
    # core_saturation_polarization_T and rail_saturation_polarization_T (B_s [T]).
    bh_extension: mu0
  flux_map: {}                     # takes no keys: the maps follow from fem.pad (cache key)
  # The complete model's pad (magbrake_sim.fem.pad.PadGeometry; models `flux_map` and `fem`).
  # Every value here enters the flux maps' cache key; the keys not listed keep their defaults
  # (pad.py). Other keys of `fem` are options of the in-loop model (remesh_fraction, rtol, ...).
  fem:
    pad:
      pole_height_m: 0.045         # [assumed] pole shoe height above the face
      yoke_height_m: 0.025         # [assumed]
      coil_thickness_m: 0.012      # [assumed] radial build of the 95 turns
      rail_head_width_m: 0.072     # [paper] UIC 60 head (flat top: crown radii ignored)
      rail_head_height_m: 0.051    # [assumed] UIC 60 head simplified to a 72 × 51 mm box
      rail_length_m: 0.300         # [assumed] rail fraction under one pad
      contact_gap_m: 1.0e-4        # [assumed] residual air of touching rough faces: the
                                   #   FEM solves gap y at air gap y + 0.1 mm (as g0 above)
      pad_bh_csv: bh_m19_silicon_steel.csv    # [paper] 3 % Si steel (Fig. 8's kind)
      rail_bh_csv: bh_1018_carbon_steel.csv   # [assumed] no published R260 rail curve
      symmetry: quarter            # [derived] the normal problem is symmetric in x and z
      min_size_m: 0.004            # [derived] mesh controls: force within 0.8 % and ψ within
      max_size_m: 0.04             #   1.2 % of the finest mesh of benchmarks/results_fem.md
      growth_rate: 1.6             #   (section 2); ≈ 10-25 k DOFs for the quarter model
    # The in-loop model `fem` (solved at every evaluation) on the paper's resolution instead:
    # 1600 bricks for the quarter model (the paper: 1588), 2960 DOFs; its force is within
    # 1.4 % and ψ within 3 % of the maps' mesh (benchmarks/results_fem.md section 1). Not
    # part of the maps' cache key.
    mesh:
      min_size_m: 0.01             # [derived] see above
      max_size_m: 0.06             # [derived]
      growth_rate: 3.0             # [derived]

mechanics:
  gravity_m_s2: [0.0, -9.81, 0.0]  # [m/s²] standard gravity, −y: the pad sits above the rail
  contact:
    stiffness_N_per_m: 2.5e8       # [assumed] per corner: 1e9 N/m per pad, steel on steel
    damping_N_s_per_m: 8.0e4       # [assumed] ≈ critical for 30 kg on 1e9 N/m
  friction:                        # [assumed] the shape of the paper's Fig. 10
    sliding_speed_m_s: [0.0, 0.002, 0.01, 0.1, 1.0, 10.0]  # [m/s] s
    coefficient: [0.0, 0.15, 0.25, 0.2, 0.15, 0.1]        # [1] f(s)

# Section 4's test: contact until the current is steady, force ramp until detachment, lift,
# hold, lower, dwell, then the next pull (magbrake_sim/sequence.py).
sequence:
  detachments: 2                   # [paper] two consecutive detachments (0: contact phase only)
  contact_min_s: 0.05              # [s] [assumed] shortest contact phase before the pull
  contact_max_s: 2.0               # [s] [assumed] the pull starts by then even if not steady
  steady_current_tolerance_per_s: 0.02  # [1/s] [assumed] steady: |dI/dt| / I below this
  pull_rate_N_per_s: 40000.0       # [N/s] [assumed] actuator force ramp of the pull
  detachment_gap_m: 5.0e-4         # [m] [assumed] a pad is detached once its gap exceeds this
  after_detachment: lift           # [paper] the pad is lifted off (release: force set to 0)
  lift_gap_m: 0.01                 # [m] [assumed] gap the lifted pad is held at
  lift_time_s: 0.25                # [s] [assumed] hold after the last detachment, then lower
  dwell_s: 0.3                     # [s] [assumed] in contact between two pulls
  servo_bandwidth_rad_s: 40.0      # [rad/s] [assumed] lift and lower moves settle in ≈ 0.15 s

simulation:
  method: auto                     # compiled where it applies, else stiff (summary says why)
  stiff_solver: Radau              # scipy's implicit Runge-Kutta (stiff method)
  rtol: 1.0e-5                     # [1] relative tolerance of the adaptive methods
  output_interval_s: 5.0e-4        # [s] timeseries.csv row spacing
  fixed_step_s: 5.0e-5             # [s] step of method fixed (the ROS graph's tick)
  # method compiled: pads with equal parameters and states (identical pads in parallel) are
  # integrated once with their multiplicity, exactly (false: every pad integrated)
  group_identical_pads: true       # [derived] exact for identical pads in parallel
