( expect: 5: G2: the end point is not on the arc )
( the end point is 0.5 mm off the circle the start and the centre give )
G21 G90
G1 X0 Y0 Z0 F1200
G2 X10.5 Y0 I5 J0
