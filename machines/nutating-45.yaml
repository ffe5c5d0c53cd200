name: nutating-45
description: >-
  Nutating (non-orthogonal) head: a C axis about Z carries a B axis inclined 45 deg in the
  Y-Z plane, pivot 180 mm above the tip; tool tilts from 0 to 90 deg. Needs Paden-Kahan
  subproblem 2 with non-orthogonal axes.
chains:
  tool:
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 0, 0]}
    - {joint: B, type: rotary, axis: [0, -0.70710678118654752, 0.70710678118654752], origin: [0, 0, 180]}
  workpiece: []
tool_axis: [0, 0, 1]
joints:
  X: {velocity: 150, acceleration: 2500, jerk: 50000, min: -1000, max: 1000}
  Y: {velocity: 150, acceleration: 2500, jerk: 50000, min: -800, max: 800}
  Z: {velocity: 120, acceleration: 2000, jerk: 40000, min: -700, max: 500}
  C: {velocity: 200, acceleration: 2000, jerk: 40000, min: -720, max: 720}
  B: {velocity: 200, acceleration: 2000, jerk: 40000, min: -200, max: 200}
controller:
  servo_rate: 1000
  fir: [0.060, 0.030]
  rapid_fir: auto  # rapids that blend (reorienting the head) on filters matched to the joint limits
  tolerance: {position: 0.05, orientation: 0.01}
  tool_offset: 10.0
