# Field-name suffixes are SI unit symbols in lower case (rosidl allows no capitals), see README.md.
# External (actuator) force on each pad, e.g. the pneumatic piston pulling the pad off the rail.
# Rejected (last valid command held) when any value is not finite or beyond the configured limit,
# when the frame is not "rail", when the length is not 3n, or when the stamp is stale.
std_msgs/Header header            # stamp: time the command was issued; frame_id: must be "rail"
float64[] force_n                 # [N] force on each pad's centre, row-major (length 3n), +y pulls away from the rail
