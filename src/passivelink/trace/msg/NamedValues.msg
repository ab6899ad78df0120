# passivelink NamedValues: trace columns no other message holds (SI units, docs/trace.md).
std_msgs/Header header

string[] names
float64[] values
