# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# Mechanical state of all n pads at tick n (6-DOF rigid bodies in the rail frame, REP-103).
# pose/twist are row-major (length 6n): [6*k + j], j over (x, y, z, alpha, beta, gamma) of pad k.
# A pad's pose is that of its face centre relative to the rail head's top surface, with small
# rotation angles about x, y, z; pose[6*k + 1] is the nominal air gap.
std_msgs/Header header            # stamp: simulation time t_n; frame_id: "rail"
uint64 tick                       # tick index n
float64[] pose                    # [m, m, m, rad, rad, rad] pose of each pad (length 6n)
float64[] twist                   # [m/s, m/s, m/s, rad/s, rad/s, rad/s] velocity of each pad (length 6n)
float64[] gap_m                   # [m] air gap at the face centre (= pose y), positive open (length n)
float64[] contact_force_n         # [N] total contact force on each pad, rail frame (length 3n)
float64[] actuator_force_n        # [N] actuator force along +y applied during the tick: what the load cell measures (length n)
bool[] in_contact                 # true while any contact point of the pad touches the rail (length n)
builtin_interfaces/Time command_stamp  # header stamp of the actuator command in force during the tick (as received; zero: none or the safe state)
