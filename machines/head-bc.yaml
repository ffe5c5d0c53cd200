name: head-bc
description: >-
  Head-head (spindle-tilting) gantry: a C axis about Z carries a B fork about Y whose pivot
  lies 150 mm above the tool tip. C is limited to +-360 deg by its cables.
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 0, 0]}
    - {joint: B, type: rotary, axis: [0, 1, 0], origin: [0, 0, 150]}
  workpiece: []
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 200, acceleration: 3000, jerk: 60000, min: -1500, max: 1500}
  Y: {velocity: 200, acceleration: 3000, jerk: 60000, min: -1000, max: 1000}
  Z: {velocity: 150, acceleration: 2500, jerk: 50000, min: -600, max: 400}
  C: {velocity: 180, acceleration: 1500, jerk: 30000, min: -360, max: 360}
  B: {velocity: 120, acceleration: 1200, jerk: 24000, min: -100, max: 100}
controller:
  servo_rate: 1000
  fir: [0.060, 0.030]
  rapid_fir: auto  # rapids that blend (reorienting the head) on filters matched to the joint limits
  tolerance: {position: 0.05, orientation: 0.01}
  tool_offset: 10.0
