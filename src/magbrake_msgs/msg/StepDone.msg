# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# A participant has published all its outputs for a tick (lockstep acknowledgement).
std_msgs/Header header            # stamp: simulation time t_n of the tick; frame_id: unused
string node                       # fully qualified name of the participant
uint64 tick                       # tick index n that was completed
float64 compute_time_s            # [s] wall-clock time spent computing this tick
