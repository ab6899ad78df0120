# passivelink Powers: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 p_m  # [W] P_m: master port power after the PC
float64 p_s  # [W] P_s: slave port power after the PC
float64 p_m_obs  # [W] P_m_obs: raw master observer power before the PC
float64 p_s_obs  # [W] P_s_obs: raw slave observer power before the PC
float64 p_ch_m  # [W] P_ch_m: power into the channel at the master port: force received x flow sent
float64 p_ch_s  # [W] P_ch_s: power out of the channel at the slave port: force sent x flow received
