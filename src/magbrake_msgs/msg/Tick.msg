# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# The clock opens tick n: every participant computes its outputs for time t_n = n * dt from
# its inputs of tick n (upstream in the exchange order) or n-1, publishes them stamped t_n with
# this tick index, then acknowledges with StepDone. Tick 0 publishes the initial state.
std_msgs/Header header            # stamp: simulation time t_n; frame_id: unused
uint64 tick                       # tick index n
float64 dt_s                      # [s] tick length (t_n - t_(n-1))
