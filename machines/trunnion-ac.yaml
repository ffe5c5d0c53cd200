name: trunnion-ac
description: >-
  A/C table-tilting 5-axis machine of the paper's example: the A (tilt) and C (rotary table)
  axes both pass through the workpiece origin. Limits are the paper's.
chains:
  tool:        # base -> tool tip; at home the tool tip is at the base origin
    - {joint: X, type: linear, axis: [1, 0, 0]}
    - {joint: Y, type: linear, axis: [0, 1, 0]}
    - {joint: Z, type: linear, axis: [0, 0, 1]}
  workpiece:   # base -> workpiece frame; at home it coincides with the base frame
    - {joint: A, type: rotary, axis: [1, 0, 0], origin: [0, 0, 0]}
    - {joint: C, type: rotary, axis: [0, 0, 1], origin: [0, 0, 0]}
tool_axis: [0, 0, 1]      # tool direction (tip towards spindle) at home, base frame
joints:                   # mm, mm/s, mm/s^2, mm/s^3; rotary: deg, deg/s, deg/s^2, deg/s^3
  X: {velocity: 30, acceleration: 500, jerk: 10000, min: -400, max: 400}
  Y: {velocity: 30, acceleration: 500, jerk: 10000, min: -400, max: 400}
  Z: {velocity: 30, acceleration: 500, jerk: 10000, min: -400, max: 400}
  A: {velocity: 286.4789, acceleration: 2864.789, jerk: 57295.78, min: -30, max: 120}   # 5 rad/s, 50 rad/s^2, 1000 rad/s^3
  C: {velocity: 286.4789, acceleration: 2864.789, jerk: 57295.78}                       # no min/max: endless
controller:
  servo_rate: 1000          # Hz
  fir: [0.100, 0.060]       # filter delays T1 >= T2 in s
  tolerance: {position: 0.3, orientation: 0.03}   # mm, rad
  tool_offset: 1.0          # H in mm: Q = P + H * O
