# The 3-RPS mechanism of Zhao, Liu and Huang's numerical example (paper, Sec. 4, Table I).
/**:
  ros__parameters:
    base_radius: 0.4          # R (m)
    platform_radius: 0.3      # r (m)
    limb_angles_deg: [0.0, 240.0, 120.0]
    link_s_length: 0.3        # l_s (m); the paper gives no value, loads on s are zero there
    link_t_length: 0.3        # l_t (m)
    # The paper's loads already include gravity and inertia, so its bodies are massless here.
    platform_mass: 0.0
    link_s_mass: [0.0]
    link_t_mass: [0.0]
    gravity: [0.0, 0.0, -9.81]
    condition_number_limit: 1000.0
