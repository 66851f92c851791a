# One robot's state in a gazesel selection.
#
# robot and identity are gazesel's own ids, unchanged (topic names and REP-155 ids use the
# mapped form, gazesel.ros2.ros_id; the message carries the original).

# the robot this entry is about
string robot

# true when a person selected this robot by gaze; identity and score are then set
bool selected

# the identity (person) who selected the robot; empty when not selected
string identity

# the mean face score of that person for this robot, in [0, 100] (the paper's scale); 0 when not selected
float64 score

# true when x and y hold the selecting person's world position
bool has_position

# the selecting person's position in the fleet's world frame (m, REP-103: x forward, y left)
float64 x
float64 y
