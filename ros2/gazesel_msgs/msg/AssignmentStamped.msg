# One robot's own entry of the selection, published on /<robot>/gazesel/assignment
# (reliable, transient-local, keep-last 1).

# stamp: the server's time of the update; frame_id: the world frame of the position
std_msgs/Header header

# the fleet, and the epoch and seq of the selection this entry comes from
string fleet
uint64 epoch
uint64 seq

Assignment assignment
