name: case2-mass-error
description: >
  Case II (Section 6.2.2) with the controllers' nominal mass 20 % above the vehicle's:
  the plant flies m = 1.045 kg, the controllers' model (model.mass) is 1.254 kg.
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
model_error: {mass: 1.2}
