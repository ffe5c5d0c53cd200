name: head-ac
description: fork head, C about Z carries A about X, pivot 120 mm above the tip
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 0, 0]}
    - {joint: A, type: rotary, axis: [1, 0, 0], origin: [0, 0, 120]}
  workpiece: []
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 250, acceleration: 4000, jerk: 80000, min: -2000, max: 2000}
  Y: {velocity: 250, acceleration: 4000, jerk: 80000, min: -1500, max: 1500}
  Z: {velocity: 150, acceleration: 3000, jerk: 60000, min: -800, max: 400}
  C: {velocity: 150, acceleration: 1500, jerk: 30000, min: -270, max: 270}
  A: {velocity: 100, acceleration: 1000, jerk: 20000, min: -110, max: 110}
controller:
  servo_rate: 2000
  fir: [0.05, 0.03, 0.01]
  tolerance: {position: 0.02, orientation: 0.01}
  tool_offset: 20.0
