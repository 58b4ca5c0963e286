name: figure-eight
description: Figure-eight at 1 m altitude with a rotor-2 fault ramping to 20% from 15 s to 20 s; 2 m/s wind.
preset: paper-experiment
controller: proposed
duration: 40.0
steady_state_start: 10.0
trajectory: {type: figure_eight, amplitude: 1.0, omega: 0.4, climb_height: 1.0, climb_rate: 0.5}
initial: {position: [0.0, 0.0, 0.0], euler_deg: [0.0, 0.0, 0.0]}
faults:
  - {t: 15.0, value: [0.0, 0.20, 0.0, 0.0], ramp: 5.0}
wind:
  schedule: [{t: 0.0, value: [2.0, 0.0, 0.0]}]
metrics: {ct_threshold: 0.1, ct_hold: 1.0}
