# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# Per-pad magnetics at tick n, from one electromagnetic model evaluated for all n pads.
# Rail frame (REP-103): x along the rail, y normal to the rail head (up, towards the pad),
# z = x cross y. An attracting force is negative along y. Vectors of all pads are stored
# row-major: element [3*k + j] is component j (x, y, z) of pad k; pose-shaped arrays use
# [6*k + j] with j over (x, y, z, alpha, beta, gamma).
std_msgs/Header header            # stamp: simulation time t_n; frame_id: "rail"
uint64 tick                       # tick index n this evaluation belongs to
string model                      # electromagnetic model that produced it (literature, lumped, table, magnetic_circuit, fem, ...)
float64[] current_a               # [A] pad currents the model was evaluated at (length n)
float64[] force_n                 # [N] force on each pad, in the rail frame (length 3n)
float64[] moment_nm               # [N m] moment on each pad about its face centre (length 3n)
float64[] flux_linkage_wb         # [Wb] flux linkage psi of each winding (length n)
float64[] incremental_inductance_h  # [H] d psi / d i at constant pose (length n)
float64[] dflux_dpose             # [Wb/m, Wb/rad] d psi / d pose at constant current (length 6n)
float64[] motional_emf_v           # [V] motional back-EMF (d psi / d pose) . twist of each winding, at the pads' pose and twist of tick n (length n)
float64[] energy_j                # [J] magnetic energy W of each pad (length n)
float64[] coenergy_j              # [J] magnetic co-energy W' = i psi - W of each pad (length n)
SolverStats solver                # statistics of this evaluation
