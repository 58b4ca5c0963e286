name: case1
description: >
  Section 6.2.1 (Case I): circle p0 = [0.5 cos 0.5t, 0.5 sin 0.5t, 1 - e^-0.5t] m, faults of Table 3,
  no wind. The paper compares the proposed controller with the no-estimator 'nonsingular' one.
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
