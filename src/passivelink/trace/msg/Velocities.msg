# passivelink Velocities: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 v_m  # [m/s] v_m: master velocity at t_n (true state)
float64 v_s  # [m/s] v_s: slave velocity at t_n (true state)
float64 r_m  # [m/s] r_m: v_m + lambda x_m from the measured state
float64 r_sd  # [m/s] r_sd: what the slave takes from the channel
float64 r_sm  # [m/s] r_sm: the same after the slave PC
