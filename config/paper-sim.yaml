# Preset: the paper's simulation (Section 5). ROS 2 params-file format; every node reads it.
# kappa1 = kappa2 = 0.8, kappa3 = kappa4 = 0.4, alpha_p = alpha_a = 0.25, L_p = 0.6, L_a = 2 (as printed).
# u_bar and delta_u_bar are not given in the paper: u_bar = 4 m/s^2, delta_u_bar = 0.1 m/s^2 are our choice;
# with a0_bar = 0.206 m/s^2 (the climb-circle) Proposition 1 needs kappa_2z < (9.81 - 0.206 - 4 - 0.1)/2 = 2.75.
/**:
  ros__parameters:
    vehicle:
      mass: 1.045
      inertia: [0.0064, 0.0064, 0.0128]
      arm_length: 0.225
      yaw_moment_coeff: 0.083
      rotor_thrust_max: 5.4
      gravity: 9.81
    position:
      k1: [0.8, 0.8, 0.8]
      k2: [0.8, 0.8, 0.8]
      alpha_p: 0.25
      u_bar: 4.0
      delta_u_bar: 0.1
      rate_hz: 120.0
    attitude:
      k3: 0.4
      k4: 0.4
      alpha_a: 0.25
      rate_hz: 200.0
      cmd_filter_wn: 50.0
      cmd_filter_zeta: 1.0
      qr_inertia: true
      shortest_path: true
    plant:
      rate_hz: 600.0
      drag_coefficient: 0.05
      motor_time_constant: 0.0
      ground: true
    observer:
      l_p: 0.6
      l_a: 2.0
