name: trunnion-bc-offset
description: >-
  B/C table-tilting machine (swivelling table): the B trunnion axis lies 60 mm below the
  workpiece origin and the C table axis is offset 25 mm in X and -10 mm in Y from it, so every
  rotation also moves the tool tip in machine coordinates.
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
  workpiece:
    - {joint: B, type: rotary, axis: [0, 1, 0], origin: [0, 0, -60]}
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [25, -10, 0]}
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 100, acceleration: 2000, jerk: 40000, min: -500, max: 500}
  Y: {velocity: 100, acceleration: 2000, jerk: 40000, min: -400, max: 400}
  Z: {velocity: 100, acceleration: 2000, jerk: 40000, min: -500, max: 300}
  B: {velocity: 180, acceleration: 1800, jerk: 36000, min: -110, max: 110}
  C: {velocity: 360, acceleration: 3600, jerk: 72000}
controller:
  servo_rate: 1000
  fir: [0.080, 0.040]
  tolerance: {position: 0.1, orientation: 0.02}
  tool_offset: 10.0
