# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# A participant has published all its outputs for a tick (lockstep acknowledgement).
std_msgs/Header header            # stamp: simulation time t_n of the tick; frame_id: unused
string node                       # name of the participant (as in the clock's participants list)
uint64 tick                       # tick index n that was completed
float64 compute_time_s            # [s] wall-clock time spent computing this tick
bool finished                     # the participant is done (e.g. the test sequence ended): the clock may stop after this tick
