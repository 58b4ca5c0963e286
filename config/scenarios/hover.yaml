name: hover
description: Take off from the origin and hold 1 m altitude; no faults, no wind.
preset: paper-experiment
controller: proposed
duration: 20.0
steady_state_start: 10.0
trajectory: {type: hover, center: [0.0, 0.0, 0.0], climb_height: 1.0, climb_rate: 0.5}
initial: {position: [0.0, 0.0, 0.0], euler_deg: [0.0, 0.0, 0.0]}
metrics: {ct_threshold: 0.05, ct_hold: 1.0}
