# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# One acquisition sample of the rig's instruments, as the rig's data acquisition publishes it
# (emulated: with noise, quantisation, bandwidth limit and sample rate from the configuration).
std_msgs/Header header            # stamp: sample time; frame_id: "rail"
uint64 sequence                   # sample counter of the acquisition, starting at 0
float64 ammeter_current_a         # [A] ammeter reading (current downstream of all pads in parallel)
float64 supply_voltage_v          # [V] supply voltage reading
float64[] load_cell_force_n       # [N] load-cell reading on each pad's piston, positive in tension (length n)
float64[] displacement_m          # [m] displacement transducer reading (gap) of each pad (length n)
