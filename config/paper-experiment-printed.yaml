# Preset: the paper's experiment gains EXACTLY AS PRINTED (Section 6.2.1). Kept for reference; it does
# NOT pass validation, on purpose:
#  - kappa4 = 5 acts through J = 0.0064 kg m^2: kappa4 * Ts / J = 5 * 0.005 / 0.0064 = 3.9 > 2, so the
#    attitude loop discretised at 200 Hz is unstable (spectral radius ~2.9), although (43) holds;
#  - alpha_p = 4 s is a 4-second estimator filter (suspect: probably 0.4 or a bandwidth 1/4).
# Use paper-experiment (the working preset) to fly; `vtolft check paper-experiment-printed` shows the reasons.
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
      alpha_p: 4.0
      u_bar: 5.0
      delta_u_bar: 0.1
    attitude:
      k3: 7.0
      k4: 5.0
      alpha_a: 0.2
