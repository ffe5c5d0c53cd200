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


def test_turns_in_place_are_measured_against_their_arc():
    """A turn of the tool axis in place (Q on a chord, so the axis on the great-circle arc): the
    planner's measure (path_errors, arc_angle) and the tests' checker give each axis's angle to
    the arc as a dense slerp of it does by brute force (the Q-chord projection they used put an
    axis on the arc up to 0.0035 rad off a 30 deg turn). The planner's measure also takes, of a
    retract and the turn at its end, the tied move whose axis is nearer, even where rounding puts
    the sample a few 1e-12 mm nearer the retract."""
    from fircnc.measure import arc_angle, path_errors

    rng = np.random.default_rng(7)
    for _ in range(40):
        o0, o1 = (v / np.linalg.norm(v) for v in rng.normal(size=(2, 3)))
        axes = rng.normal(size=(40, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
        theta = np.arccos(np.clip(o0 @ o1, -1.0, 1.0))
        f = np.linspace(0.0, 1.0, 100001)
        arc = (np.sin((1 - f) * theta)[:, None] * o0 + np.sin(f * theta)[:, None] * o1) / np.sin(theta)
        brute = np.arccos(np.clip(axes @ arc.T, -1.0, 1.0)).min(axis=1)  # within 2e-5 of the true angle
        planner = arc_angle(axes, np.tile(o0, (40, 1)), np.tile(o1, (40, 1)))
        checker = brute_force_axis_deviation(np.zeros((40, 3)), axes, np.zeros((2, 3)), np.stack([o0, o1]), 1.0)
        assert np.abs(planner - brute).max() < 3e-5 and np.abs(checker - brute).max() < 3e-5
    # a retract to (0, 0, 50), then a turn from vertical to 30 deg there; samples on the arc
    way_tip = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 50.0], [0.0, 0.0, 50.0]])
    way_axis = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.5, 0.0, np.sqrt(0.75)]])
    angle = np.linspace(0.001, 0.5, 50)
    axes = np.column_stack([np.sin(angle), np.zeros(50), np.cos(angle)])
    tips = np.tile([0.0, 0.0, 50.0 - 5e-12], (50, 1))  # a rounding below the turn's point
    tip_err, axis_err, seg = path_errors(tips, axes, way_tip, way_axis, np.ones(50, dtype=int), np.full(50, 2))
    assert np.all(seg == 1) and axis_err.max() < 1e-12 and tip_err.max() < 1e-11
