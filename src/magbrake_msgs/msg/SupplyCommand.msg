# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# Supply voltage set-point for the DC supply feeding all pads (from the test sequence or an
# external controller). Rejected (and the last valid command held) when the value is not
# finite or outside the configured limits, or when the stamp is stale.
std_msgs/Header header            # stamp: time the command was issued (sim time in lockstep); frame_id: unused
float64 supply_voltage_v          # [V] requested supply terminal voltage
