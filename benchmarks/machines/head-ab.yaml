name: head-ab
description: A/B head, A about X carries B about Y
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
    - {joint: A, type: rotary, axis: [1, 0, 0], origin: [0, 0, 200]}
    - {joint: B, type: rotary, axis: [0, 1, 0], origin: [0, 0, 100]}
  workpiece: []
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 200, acceleration: 3000, jerk: 60000, min: -1500, max: 1500}
  Y: {velocity: 200, acceleration: 3000, jerk: 60000, min: -1000, max: 1000}
  Z: {velocity: 150, acceleration: 2500, jerk: 50000, min: -600, max: 400}
  A: {velocity: 90, acceleration: 900, jerk: 18000, min: -40, max: 40}
  B: {velocity: 90, acceleration: 900, jerk: 18000, min: -40, max: 40}
controller:
  servo_rate: 1000
  fir: [0.060, 0.030]
  tolerance: {position: 0.05, orientation: 0.01}
  tool_offset: 10.0
