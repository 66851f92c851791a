# hri_msgs/msg/IdsList as defined by ROS4HRI hri_msgs 2.x (ROS 2), written out field for field
# for the independent decoder of tests/test_ros2_*.py.
std_msgs/Header header
string[] ids
