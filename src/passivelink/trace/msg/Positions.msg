# passivelink Positions: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 x_m  # [m] x_m: master position at t_n (true state)
float64 x_s  # [m] x_s: slave position at t_n (true state)
float64 x_sd  # [m] x_sd: desired slave position
float64 x_ref  # [m] x_ref: operator reference
