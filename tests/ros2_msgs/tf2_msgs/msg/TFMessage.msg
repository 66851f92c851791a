# tf2_msgs/msg/TFMessage as defined by ros2/geometry2 (Humble, Jazzy), written out field for field:
# PyPI carries no ros-jazzy-tf2-msgs wheel, so tests/make_ros2_type_hashes.py hashes this file.
geometry_msgs/TransformStamped[] transforms
