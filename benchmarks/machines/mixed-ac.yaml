name: mixed-ac
description: A head (about X) over a C table
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
    - {joint: A, type: rotary, axis: [1, 0, 0], origin: [0, 0, 150]}
  workpiece:
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 0, 0]}
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 200, acceleration: 3000, jerk: 60000, min: -1500, max: 1500}
  Y: {velocity: 200, acceleration: 3000, jerk: 60000, min: -1000, max: 1000}
  Z: {velocity: 150, acceleration: 2500, jerk: 50000, min: -600, max: 400}
  A: {velocity: 120, acceleration: 1200, jerk: 24000, min: -95, max: 95}
  C: {velocity: 300, acceleration: 3000, jerk: 60000}
controller:
  servo_rate: 1000
  fir: [0.060, 0.030]
  tolerance: {position: 0.05, orientation: 0.01}
  tool_offset: 10.0
