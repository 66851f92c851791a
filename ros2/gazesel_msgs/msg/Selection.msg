# The selection server's current decision: which person selected which robot.
#
# Published by `gazesel serve --ros2` on /gazesel/selection, reliable and transient-local
# (keep-last 1), so a late subscriber with a transient-local reader gets the current one.

# stamp: the server's time of this update; frame_id: the world frame of the positions
std_msgs/Header header

# the fleet this selection belongs to (gazesel's id, unchanged)
string fleet

# drawn when a server starts; seq counts the changes within one epoch
uint64 epoch
uint64 seq

# the robots whose reports are live
string[] alive

# one entry per live robot
Assignment[] entries
