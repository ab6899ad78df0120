# builtin_interfaces/Time (ROS 2).
int32 sec
uint32 nanosec
