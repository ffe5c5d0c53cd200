( The two-move tool-path of the paper's Table 1, F = 30 mm/s )
( tool tip X Y Z in mm, tool axis I J K in the workpiece frame )
G21 G90 G94
G1 X0.0 Y0.0 Z0.0 I-0.108 J-0.365 K0.925 F1800
X12.0 Y3.0 Z4.5 I0.518 J-0.155 K0.841
X6.0 Y12.0 Z6.0 I0.142 J0.381 K0.914
M30
