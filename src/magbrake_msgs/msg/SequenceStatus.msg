# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# State of the detachment test sequence (latched: published when it changes). Detachments are
# listed as parallel arrays, one entry per detachment of any pad, in the order they happened.
std_msgs/Header header            # stamp: simulation time of the change; frame_id: unused
uint64 tick                       # tick index of the change
string phase                      # contact, pull, hold, lower, dwell, done (or "off": external control)
uint32 cycles_completed           # [1] detachment cycles completed on every pad
bool finished                     # true once the sequence is done
uint32[] detachment_pad           # [1] 1-based pad number
uint32[] detachment_cycle         # [1] 1-based cycle number
float64[] detachment_time_s       # [s] instant the pad's contact force vanished
float64[] detachment_force_n      # [N] actuator (load-cell) force at that instant
float64[] phase_time_s            # [s] start time of each phase entered so far ...
string[] phase_name               # ... and its name
