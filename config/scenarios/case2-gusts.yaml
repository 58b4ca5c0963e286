name: case2-gusts
description: >
  Case II (Section 6.2.2) with two standard gusts on top of the 4 m/s wind and the turbulence:
  a discrete 1-cosine gust (CS-25.341 shape) of 3 m/s along +y, 20 m long passing at 4 m/s (5 s) from
  t = 12 s, and a sinusoidal gust of 1 m/s along +x with a 4 s period from t = 25 to 35 s.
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
  gusts:
    - {type: 1-cosine, amplitude: [0.0, 3.0, 0.0], length: 20.0, speed: 4.0, start: 12.0}
    - {type: sine, amplitude: [1.0, 0.0, 0.0], period: 4.0, phase: 0.0, start: 25.0, end: 35.0}
