# Preset: the paper's experiment (Section 6.2.1), WORKING version. ROS 2 params-file format.
# Same as paper-experiment-printed except the two printed values that cannot fly here, chosen by the preset
# study of `vtolft reproduce` (vtolft_ros/studies/presets.py; table in REPRODUCTION.md) with a rule fixed
# BEFORE the runs: (1) `vtolft check` passes, with a gain margin of 2 on the rate loop (k4 Ts/J <= 1);
# (2) on Cases II and III (case2, case3-ex1, case3-ex2), in every run (turbulence off and seeds 1-16):
# no crash, CT <= 2 x 3 s, SD <= the paper's (0.1004 / 0.1202 / 0.2361 m); (3) the smallest change from the
# printed values, |log10(alpha_p / 4)| + |log10(k4 / 5)|. Grid: alpha_p in 4, 2, 1, 0.4, 0.25, 0.16, 0.1,
# 0.063, 0.04, 0.025 s (the readings of the printed "4": a 4 s filter, a 4 1/s bandwidth = 0.25 s, a misprint
# of 0.4 or 0.04 s) x k4 in 0.5, 1, 2.
#  - attitude.k4: 5 -> 1.0. The rate damping acts through J = 0.0064 kg m^2; at 200 Hz,
#    k4 * Ts / J = 5 * 0.005 / 0.0064 = 3.9 makes the discretised attitude loop unstable
#    (spectral radius 2.9). k4 = 1.0 gives k4 Ts / J = 0.78 (2.0 would be 1.56: no gain margin of 2).
#  - position.alpha_p: 4 -> 0.1 s. Measured (Cases II-III, 17 runs each, k4 = 1): alpha_p >= 1 s crashes in
#    every wind run; 0.4 s: CT 26-40 s (or never), SD 0.13-0.19 m; 0.25 s (the 4 1/s reading): CT 5.9-31 s,
#    SD up to 0.129 m > 0.1202; 0.16 s (the choice of the same rule over seeds 1-8 only): CT 4.5-16.4 s, seed 13
#    fails (its climb-out transient rings through the 0.1 m band for only 0.76 s < the 1 s hold); 0.1 s: CT
#    0-4.3 s, SD 0.021-0.037 m (51/51 pass, worst CT margin 1.72 s, worst SD margin 0.067 m; also 51/51 on the
#    held-out seeds 17-32). CT = 0 in some runs: |e| stays below 0.1 m for the first 1 s of the climb (the CT
#    definition, first 1 s below 0.1 m, is kept as defined). 0.04 s (the 0.04 misprint reading) gives CT
#    2.7-3.1 s, the paper's 3 s, but is a larger change.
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
      alpha_p: 0.1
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
    # 'Observer' baseline (Section 5, refs. [11, 18, 33]): nonlinear disturbance observer gains, as printed.
    # With l_p = 1/alpha_p and l_a = 1/alpha_a it is exactly the dynamics estimator (test_baselines);
    # the paper's comparison is one of bandwidths (0.6 and 2 rad/s against 1/0.25 = 4 rad/s).
    observer:
      l_p: 0.6
      l_a: 2.0
    # PX4-style cascaded PID baseline (Section 6.2.2, vtolft_ros.core.pid). The paper's gains, as printed, are
    # PX4's (pre-v1.11) defaults, which act on NORMALISED thrust (0..1 of the full 4 f_max) and NORMALISED torque
    # (-1..1 of the largest torque the rotors can make about an axis). They are kept in those units here and
    # converted to SI by the controller:
    #   acc_scale: 0 = derive 4 f_max / m = 21.6 / 1.045 = 20.67 m/s^2 per unit thrust (= g / hover thrust 0.475;
    #              PX4 v1.11 made the same conversion, g / MPC_THR_HOVER, for its MPC_*_VEL_*_ACC gains), so
    #              K_P2 = (0.09, 0.09, 0.2) -> (1.86, 1.86, 4.13) (m/s^2)/(m/s), K_I = (0.02, 0.02, 0.05) ->
    #              (0.41, 0.41, 1.03) (m/s^2)/m, K_D = (0.01, 0.01, 0) -> (0.21, 0.21, 0) s;
    #   torque_scale: 0 = derive (l f_max, l f_max, 2 C f_max) = (1.215, 1.215, 0.896) N m per unit torque, so
    #              K_P2 = 0.15 -> 0.182 N m s/rad about x/y (rate bandwidth 0.182 / J_x = 28 rad/s),
    #              K_I = 0.05 -> 0.061 N m/rad, K_D = 0.003 -> 0.0036 N m s^2/rad.
    # K_P1 (position, 1/s) and K_P1 (attitude, 1/s) are SI already. The remaining values are PX4 defaults
    # (the paper gives none): tilt 35 deg, thrust 0.12..1, D-term filters 5 Hz / 30 Hz, rate integrator limit 0.3.
    pid:
      pos_p: [0.95, 0.95, 1.0]       # K_P1, position loop
      vel_p: [0.09, 0.09, 0.2]       # K_P2, velocity loop (normalised)
      vel_i: [0.02, 0.02, 0.05]      # K_I (normalised)
      vel_d: [0.01, 0.01, 0.0]       # K_D (normalised)
      att_p: [7.0, 7.0, 7.0]         # K_P1, attitude loop
      rate_p: [0.15, 0.15, 0.15]     # K_P2, rate loop (normalised)
      rate_i: [0.05, 0.05, 0.05]     # K_I (normalised)
      rate_d: [0.003, 0.003, 0.003]  # K_D (normalised)
      acc_scale: 0.0                 # 0 = 4 f_max / m (see above)
      torque_scale: [0.0, 0.0, 0.0]  # 0 = (l f_max, l f_max, 2 C f_max) (see above)
      tilt_max_deg: 35.0
      vel_max: 5.0
      vel_max_z: 3.0
      thr_min: 0.12
      thr_max: 1.0
      vel_d_cutoff_hz: 5.0
      rate_d_cutoff_hz: 30.0
      rate_i_limit: 0.3
      rate_max_deg: [220.0, 220.0, 200.0]
      acc_feedforward: true
