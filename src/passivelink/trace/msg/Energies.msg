# passivelink Energies: trace columns in SI units (docs/trace.md); NaN where the controller lacks one.
std_msgs/Header header  # stamp: t of the control period, from the start of the run; frame_id: empty

float64 e_m  # [J] E_m: master port energy after the PC
float64 e_s  # [J] E_s: slave port energy after the PC
float64 e_m_obs  # [J] E_m_obs: integral of the raw master observer power
float64 e_s_obs  # [J] E_s_obs: integral of the raw slave observer power
float64 e_bact  # [J] E_Bact: energy dissipated by the adaptive damping, integral B_act v_m^2 dt
