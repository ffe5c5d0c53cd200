( Blending changes along a program: G64 P (mm) Q (rad), G61 exact stop, G4 dwell, M0 stop, )
( spindle and coolant codes that do not move anything. )
G21 G90 G94
M3 S8000 M8
G1 X0 Y0 Z0 I0 J0 K1 F2400
G64 P0.05 Q0.01
X10 I0.05 J0 K0.9987
Y10
X0 I0 J0.05 K0.9987
G64 P0.3
Y0 I0 J0 K1
X10 Y-5
G61
X20 Y-5
X20 Y5
G4 P0.5
G64
X30 Y5 I0.1 J0 K0.995
M1
X30 Y15
M9 M5
M30
