# passivelink Waves: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 wave_u  # [sqrt(W)] wave_u: forward wave sent at step n
float64 wave_v  # [sqrt(W)] wave_v: backward wave sent at step n
