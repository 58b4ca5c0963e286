# Preset: the paper's experiment (Section 6.2.1), WORKING version. ROS 2 params-file format.
# Same as paper-experiment-printed except two values the printed set cannot fly with here:
#  - attitude.k4: 5 -> 1.0. The rate damping acts through J = 0.0064 kg m^2; at 200 Hz,
#    k4 * Ts / J = 5 * 0.005 / 0.0064 = 3.9 makes the discretised attitude loop unstable
#    (spectral radius 2.9). k4 = 1.0 gives k4 Ts / J = 0.78 (spectral radius < 1).
#  - position.alpha_p: 4 -> 0.25 s. A 4 s estimator filter is far slower than the loop it serves
#    (with it the vehicle drifts metres off the circle in case2); 0.25 s is the paper's simulation
#    value, which its Section 6.1 names as the starting point of the tuning.
# K1 = 4 I, K2 = diag(0.1, 0.1, 0.15), kappa3 = 7, alpha_a = 0.2, u_bar = 5, delta_u_bar = 0.1 as printed.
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
      k1: [4.0, 4.0, 4.0]
      k2: [0.1, 0.1, 0.15]
      alpha_p: 0.25
      u_bar: 5.0
      delta_u_bar: 0.1
      rate_hz: 120.0
    attitude:
      k3: 7.0
      k4: 1.0
      alpha_a: 0.2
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
