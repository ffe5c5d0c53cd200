( expect: 4: outside the reach )
G21 G90
G1 X0 Y0 Z0 I0 J0 K1 F1200
X10 I0 J0 K-1
X20
