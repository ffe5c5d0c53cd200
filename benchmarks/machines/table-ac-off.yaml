name: table-ac-off
description: A/C trunnion with A axis 80 mm below the table top and C offset 5 mm in Y
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
  workpiece:
    - {joint: A, type: rotary, axis: [1, 0, 0], origin: [0, 0, -80]}
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 5, 0]}
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 500, acceleration: 5000, jerk: 100000, min: -500, max: 500}
  Y: {velocity: 500, acceleration: 5000, jerk: 100000, min: -400, max: 400}
  Z: {velocity: 400, acceleration: 5000, jerk: 100000, min: -500, max: 300}
  A: {velocity: 360, acceleration: 3600, jerk: 72000, min: -120, max: 30}
  C: {velocity: 720, acceleration: 7200, jerk: 144000}
controller:
  servo_rate: 4000
  fir: [0.04, 0.02]
  tolerance: {position: 0.01, orientation: 0.005}
  tool_offset: 5.0
