# passivelink Forces: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 f_h  # [N] f_h: operator force on the master over the period
float64 f_e  # [N] f_e: force the slave applies to the environment over the period
float64 f_fb  # [N] f_fb: force felt by the operator: -(force applied to the master device)
float64 f_s  # [N] f_s: force applied to the slave by its actuator
