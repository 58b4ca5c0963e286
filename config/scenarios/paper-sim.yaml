name: paper-sim
description: >
  Section 5 of the paper: climbing circle p0 = [5 cos 0.2t, 5 sin 0.2t, 5 (1 - e^-0.1t)] m from
  p(0) = [0, -2, 0] m and roll 20 deg, rotor faults of Table 1. The paper's wind model (its ref. [34])
  is unavailable: we use a 2 m/s mean wind along +x with light Dryden turbulence (assumption).
preset: paper-sim
controller: proposed
duration: 150.0
steady_state_start: 10.0
trajectory: {type: circle, radius: 5.0, omega: 0.2, climb_height: 5.0, climb_rate: 0.1}
initial: {position: [0.0, -2.0, 0.0], euler_deg: [20.0, 0.0, 0.0]}
faults:   # Table 1
  - {t: 40.0, value: [0.0, 0.0, 0.35, 0.0]}
  - {t: 100.0, value: [0.0, 0.0, 0.10, 0.30]}
wind:
  schedule: [{t: 0.0, value: [2.0, 0.0, 0.0]}]
  turbulence: {sigma: [0.3, 0.3, 0.15], length_scale: [200.0, 200.0, 50.0], airspeed: 5.0, seed: 1}
metrics: {ct_threshold: 0.1, ct_hold: 1.0}
