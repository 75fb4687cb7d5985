# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# Supply circuit state at tick n: the DC supply feeds n pads in parallel through one ammeter.
# Per-pad arrays have one entry per pad (index 0 = pad 1); all arrays have the same length n.
std_msgs/Header header            # stamp: simulation time t_n of this state; frame_id: unused ("")
uint64 tick                       # tick index n (t_n = n * dt); tick 0 is the initial state
float64 supply_voltage_v          # [V] supply terminal voltage applied during the tick
float64 ammeter_current_a         # [A] current through the ammeter (sum of the pad currents)
float64[] pad_current_a           # [A] winding current of each pad at t_n
float64[] winding_temperature_k   # [K] lumped winding temperature of each pad at t_n
float64[] winding_resistance_ohm  # [ohm] winding resistance of each pad at its temperature (NaN if unknown)
builtin_interfaces/Time command_stamp  # header stamp of the supply voltage command in force during the tick (as received; zero: none or the safe state)
