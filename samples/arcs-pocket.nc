( A rounded-rectangle pocket from arcs: a helical entry, G2/G3 corners of 5 and 2 mm radius, )
( an R-format arc, and an arc in the ZX plane (G18). Arcs become chords within 1 um. )
G21 G90 G94 G17
G0 X20 Y0 Z5
G1 Z1 F600
G3 X20 Y0 Z-2 I-5 J0 F900          ( helical entry: one turn down 3 mm )
G1 X30 Y0 F1800
G3 X35 Y5 I0 J5
G1 Y15
G3 X30 Y20 I-5 J0
G1 X10
G3 X5 Y15 I0 J-5
G1 Y5
G3 X10 Y0 I5 J0
G1 X18
G2 X20 Y2 R2
G1 Y10
G18 G2 X28 Z-2 I4 K0              ( a half round bump in the ZX plane )
G17 G1 X30
G0 Z5
M30
