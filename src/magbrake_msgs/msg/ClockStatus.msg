# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# State of the simulation clock (latched: transient-local, published on every change and at a
# low rate while running).
uint8 MODE_LOCKSTEP = 0           # advance when every participant acknowledged the tick
uint8 MODE_REALTIME = 1           # advance on wall-clock time scaled by rate_factor
uint8 STATE_IDLE = 0              # not started yet
uint8 STATE_RUNNING = 1
uint8 STATE_PAUSED = 2
uint8 STATE_FINISHED = 3          # end time reached
uint8 STATE_FAULT = 4             # stopped on a fault (see fault): no tick opens any more, the supply goes to its safe state; the run failed
std_msgs/Header header            # stamp: simulation time of the current tick; frame_id: unused
uint8 mode                        # MODE_*
uint8 state                       # STATE_*
uint64 tick                       # current tick index n
float64 dt_s                      # [s] tick length
float64 end_time_s                # [s] simulation time at which the clock stops (inf: never)
float64 rate_factor               # [1] real-time mode: simulated seconds per wall-clock second
float64 achieved_rate_factor      # [1] measured simulated/wall-clock ratio since start or resume
uint64 overruns                   # [1] real-time ticks whose acknowledgements came after their deadline
float64 latency_p50_s             # [s] real time: median time from a tick's wall-clock time to its last acknowledgement, since start (NaN: none yet)
float64 latency_p99_s             # [s] real time: 99th percentile of the same
string[] participants             # nodes whose StepDone the clock waits for
string[] waiting_for              # participants that have not acknowledged the current tick
string fault                      # STATE_FAULT: what went wrong, naming the node(s) or the overruns ('' otherwise)
