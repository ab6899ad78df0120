# std_msgs/Header (ROS 2), shipped so the definitions are self-contained.
builtin_interfaces/Time stamp
string frame_id
