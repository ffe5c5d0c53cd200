( expect: 3: no feed )
G21 G90 G94
G1 X0 Y0 Z0
X10
