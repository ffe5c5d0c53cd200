( The tool axis sweeps through the vertical: the A = 0 / B = 0 singularity of most machines )
G21 G90 G94
G1 X0 Y0 Z0 I0 J-0.3 K0.954 F1200
X10 Y2 I0 J-0.1 K0.995
X20 Y4 I0 J0 K1
X30 Y6 I0 J0.1 K0.995
X40 Y8 I0 J0.3 K0.954
X40 Y20 I0.2 J0.2 K0.959
X20 Y20 I0 J0 K1
X0 Y20 I-0.2 J-0.2 K0.959
M30
