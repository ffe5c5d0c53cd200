( Zigzag with full reversals and sharp 170-degree turns, tool tilting back and forth )
G21 G90 G94
G1 X0 Y0 Z0 I0 J0 K1 F2400
X20 Y0.5 I0.2 J0 K0.98
X0 Y1.0 I-0.2 J0 K0.98
X20 Y1.5 I0.2 J0 K0.98
X0 Y2.0 I0 J0.1 K0.995
X20 Y2.0
X0 Y2.0 I0 J0 K1
X10 Y10 I0.1 J0.1 K0.99
X10.5 Y0 I-0.1 J0.1 K0.99
X11 Y10 I0 J0 K1
M30
