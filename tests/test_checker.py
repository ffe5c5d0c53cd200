"""The brute-force checker of the tests judges the part of the path being cut."""

import numpy as np

from conftest import brute_force_axis_deviation


def test_the_axis_checker_matches_samples_to_the_moves_in_order():
    """A path out and back 10 um beside itself: out along x with the tool vertical, back with it
    tilted 0.1 rad. Samples on the way out lie nearer the way back at some points, but
    the tool does not go back along the program: matched in order, the way out is within 1e-9
    rad; a sample on the way out with the way back's axis is 0.1 rad off; and a sample farther than
    the band from every move is inf."""
    tilt = 0.1
    up, tilted = np.array([0.0, 0.0, 1.0]), np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    way_tip = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.01, 0.0], [0.0, 0.01, 0.0]])
    way_axis = np.array([up, up, tilted, tilted])
    x = np.linspace(0.0, 10.0, 101)
    out_tip = np.column_stack([x, np.full_like(x, 0.006), np.zeros_like(x)])  # nearer the way back
    back_tip = np.column_stack([x[::-1], np.full_like(x, 0.01), np.zeros_like(x)])
    tip = np.concatenate([out_tip, back_tip])
    axis = np.concatenate([np.tile(up, (101, 1)), np.tile(tilted, (101, 1))])
    assert brute_force_axis_deviation(tip, axis, way_tip, way_axis, 0.02).max() <= 1e-9
    wrong = axis.copy()
    wrong[50] = tilted
    assert abs(brute_force_axis_deviation(tip, wrong, way_tip, way_axis, 0.02).max() - tilt) <= 1e-9
    far = tip.copy()
    far[60, 1] = 0.5
    assert np.isinf(brute_force_axis_deviation(far, axis, way_tip, way_axis, 0.02).max())
