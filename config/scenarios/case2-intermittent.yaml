name: case2-intermittent
description: >
  Case II (Section 6.2.2): the first Table 3 fault from 10 s, then the 30 % loss on rotor 1 added
  intermittently on top of it: on in the windows [20, 22) s and [24, 25) s, then a loose connector
  from 28 s to 36 s (period 2 s, on 50 % of it).
preset: paper-experiment
controller: proposed
duration: 40.0
steady_state_start: 10.0
trajectory: {type: circle, radius: 0.5, omega: 0.5, climb_height: 1.0, climb_rate: 0.5}
initial: {position: [0.5, 0.0, 0.0], euler_deg: [0.0, 0.0, 0.0]}
faults:   # Table 3, the second fault intermittent
  - {t: 10.0, value: [0.0, 0.0, 0.10, 0.15]}
  - {windows: [[20.0, 22.0], [24.0, 25.0]], value: [0.30, 0.0, 0.10, 0.15]}
  - {t: 28.0, value: [0.30, 0.0, 0.10, 0.15], period: 2.0, duty: 0.5, until: 36.0}
metrics: {ct_threshold: 0.1, ct_hold: 1.0}
wind:
  schedule: [{t: 0.0, value: [4.0, 0.0, 0.0]}]
  turbulence: {sigma: [0.3, 0.3, 0.15], length_scale: [50.0, 50.0, 20.0], airspeed: 4.0, seed: 2}
