name: mixed-bc
description: >-
  Mixed table/head machine: a B head about Y (pivot 120 mm above the tip) and an endless
  C rotary table about Z through the workpiece origin.
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
    - {joint: B, type: rotary, axis: [0, 1, 0], origin: [0, 0, 120]}
  workpiece:
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 0, 0]}
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 80, acceleration: 1500, jerk: 30000, min: -800, max: 800}
  Y: {velocity: 80, acceleration: 1500, jerk: 30000, min: -600, max: 600}
  Z: {velocity: 60, acceleration: 1200, jerk: 25000, min: -500, max: 300}
  B: {velocity: 90, acceleration: 900, jerk: 18000, min: -95, max: 95}
  C: {velocity: 180, acceleration: 1800, jerk: 36000}
controller:
  servo_rate: 1000
  fir: [0.080, 0.040]
  tolerance: {position: 0.1, orientation: 0.02}
  tool_offset: 5.0
