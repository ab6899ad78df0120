# passivelink Delays: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 t1  # [s] T1: age at t_n of the forward packet in use
float64 t2  # [s] T2: age at t_n of the backward packet in use
float64 tdot1  # [-] Tdot1: forward delay-rate estimate
float64 tdot2  # [-] Tdot2: backward delay-rate estimate
float64 delay_fwd  # [s] delay_fwd: realised delay of the forward packet sent at step n (NaN = lost)
float64 delay_bwd  # [s] delay_bwd: realised delay of the backward packet sent at step n (NaN = lost)
