# hri_msgs/msg/NormalizedRegionOfInterest2D as defined by ROS4HRI hri_msgs 2.x (ROS 2),
# written out field for field: a region in normalised image coordinates [0, 1], c a confidence.
std_msgs/Header header
float32 xmin
float32 ymin
float32 xmax
float32 ymax
float32 c
