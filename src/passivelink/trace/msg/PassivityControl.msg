# passivelink PassivityControl: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 alpha  # [N s/m] alpha: master impedance-PC gain
float64 beta  # [m/(N s)] beta: slave PC gain
float64 b_act  # [N s/m] B_act: adaptive master damping, eq 30
