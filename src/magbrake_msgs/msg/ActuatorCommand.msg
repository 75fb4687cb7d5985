# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# Actuator force on each pad: the pneumatic piston pulling the pad off the rail along +y,
# through the pad's centre of mass (the rig's force control, Eq 17 of the reference paper).
# Rejected (last valid command held) when any value is not finite or beyond the configured
# limits, when the frame is not "rail", when the length is not n, or when the stamp is stale.
std_msgs/Header header            # stamp: time the command was issued; frame_id: must be "rail"
float64[] force_n                 # [N] actuator force on each pad along +y, positive pulls away from the rail (length n)
