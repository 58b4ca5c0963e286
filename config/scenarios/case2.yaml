name: case2
description: >
  Section 6.2.2 (Case II): circle p0 = [0.5 cos 0.5t, 0.5 sin 0.5t, 1 - e^-0.5t] m, faults of Table 3,
  with a persistent 4 m/s wind (fan) along +x and light turbulence. Paper: proposed vs PID.
  Start on the ground below p0(0).
preset: paper-experiment
controller: proposed
duration: 40.0
steady_state_start: 10.0
trajectory: {type: circle, radius: 0.5, omega: 0.5, climb_height: 1.0, climb_rate: 0.5}
initial: {position: [0.5, 0.0, 0.0], euler_deg: [0.0, 0.0, 0.0]}
faults:   # Table 3
  - {t: 10.0, value: [0.0, 0.0, 0.10, 0.15]}
  - {t: 20.0, value: [0.30, 0.0, 0.0, 0.0]}
metrics: {ct_threshold: 0.1, ct_hold: 1.0}
wind:
  schedule: [{t: 0.0, value: [4.0, 0.0, 0.0]}]
  turbulence: {sigma: [0.3, 0.3, 0.15], length_scale: [50.0, 50.0, 20.0], airspeed: 4.0, seed: 2}
