( Rectangular pocket with a vertical tool: on an A/C table this is the A = 0 singularity, )
( where C is free and must stay where it is. Rapid approach, plunge, two passes. )
N10 G21 G90 G94 G17 G40 G49 G80
N20 G0 X0 Y0 Z5 I0 J0 K1
N30 G1 Z-2 F300
N40 G1 X30 F1800
N50 Y20
N60 X0
N70 Y2
N80 X28
N90 Y18
N100 X2
N110 Y4
N120 G0 Z5
N130 M30
