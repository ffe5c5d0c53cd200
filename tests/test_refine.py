"""Speeding up again the moves the measured repair cut deeper than their limits need."""

import numpy as np
import pytest

from conftest import assert_within_bounds, write_program
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.engine import plan_program
from fircnc.planner import REFINE_RAMP, PlanOptions, _ramped, plan_window
from fircnc.programs import moves_to_gcode


def near_pole_line(miss: float) -> str:
    """20 mm along X while the tool tilts from +0.05 to -0.05 rad about Y, passing ``miss`` rad
    beside the vertical (the singularity of an A/C table)."""
    n = 21
    tilt = np.linspace(0.05, -0.05, n)
    tip = np.column_stack([np.linspace(0, 20, n), np.zeros(n), np.zeros(n)])
    axis = np.column_stack([np.sin(tilt), np.full(n, np.sin(miss)), np.ones(n)])
    return "\n".join(moves_to_gcode(tip, axis, 1800, rapid_first=False)) + "\n"


@pytest.mark.parametrize("miss", [0.016, 0.02])  # just outside the cone (0.015 rad)
def test_refinement_is_faster_and_within_bounds(tmp_path, miss):
    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, near_pole_line(miss)), machine)
    plain = plan_window(program, machine, PlanOptions.for_machine(machine, refine=False))
    options = PlanOptions.for_machine(machine)
    refined = plan_window(program, machine, options)
    assert refined.plan.duration < plain.plan.duration - 0.01  # it found real time, not rounding
    # no move slower than the repair left it, except by the small cuts a trial gives neighbours
    assert np.all(refined.feed_scale <= plain.feed_scale * 1.05)
    traj = refined.trajectory
    assert_within_bounds(traj, program, machine, options)


@pytest.mark.parametrize("miss", [0.006, 0.012])
def test_a_pass_beside_the_pole_within_the_cone_costs_little(tmp_path, miss):
    """A line whose tool axis passes inside the cone beside the A/C table's pole: the free C is
    bridged along the path onto the other solution (it stays nearly still while A tilts through
    zero), so the line plans within 7 % of the same line straight through the pole (the bridge
    that followed C's branch took 1.74 s at 6 mrad, after refinement, against 0.83 s), every
    sample within the limits and tolerances (brute force)."""
    machine = load_machine("trunnion-ac")
    options = PlanOptions.for_machine(machine)
    through = plan_window(parse_program(write_program(tmp_path, near_pole_line(0.0)), machine), machine, options)
    program = parse_program(write_program(tmp_path, near_pole_line(miss)), machine)
    beside = plan_window(program, machine, options)
    assert beside.plan.duration <= 1.07 * through.plan.duration
    traj = beside.trajectory
    assert_within_bounds(traj, program, machine, options)


def test_a_circle_of_short_chords_far_within_the_limits_runs_near_its_feed(tmp_path):
    """A 20 mm circle in 144 moves of 0.87 mm (the tool tilted 20 deg, C following) on head-bc at
    F1500, whose joints never come near their limits (X and Y at 35 of 200 mm/s): the rest-to-rest
    feeds stretch each move to the filters' 90 ms, and the speed-up trials must take it back to
    within 20 % of the time at the programmed feed (1.14x, a first step as far as the moves'
    ratios allow; stepping half-way to the feed whatever the ratios, the trials overshot and
    ended at 1.29x). Within bounds (brute force)."""
    machine = load_machine("head-bc")
    n, tilt = 144, np.radians(20.0)
    a = 2 * np.pi * np.arange(1, n + 1) / n
    tip = np.vstack([[20.0, 0.0, 10.0], np.column_stack([20 * np.cos(a), 20 * np.sin(a), np.zeros(n)])])
    tip = np.vstack([tip[:1], [20.0, 0.0, 0.0], tip[1:]])
    axis = np.vstack([[np.sin(tilt), 0, np.cos(tilt)]] * 2 + [np.column_stack(
        [np.sin(tilt) * np.cos(a), np.sin(tilt) * np.sin(a), np.full(n, np.cos(tilt))])])
    program = parse_program(write_program(tmp_path, "\n".join(moves_to_gcode(tip, axis, 1500)) + "\n"), machine)
    options = PlanOptions.for_machine(machine)
    planned = plan_window(program, machine, options)
    at_feed = float(np.linalg.norm(np.diff(program.tip, axis=0), axis=1)[1:].sum()) / 25.0
    rapid_in = planned.plan.end[0]
    assert planned.plan.duration - rapid_in < 1.2 * at_feed
    assert_within_bounds(planned.trajectory, program, machine, options)


def _ramped_in_sequence(scale, trial_scale, blended):
    """The ramp as its definition reads: forwards, then backwards, each move's speed-up capped at
    REFINE_RAMP times its (already capped) neighbour's across a blended corner."""
    gain = scale / trial_scale
    asked = gain.copy()
    for order in (range(1, len(gain)), range(len(gain) - 2, -1, -1)):
        for k in order:
            j = k - 1 if order.step == 1 else k + 1
            if blended[min(j, k)]:
                gain[k] = min(gain[k], max(gain[j], 1.0) * REFINE_RAMP)
    return np.where(gain < asked, scale / gain, trial_scale)


def test_the_speed_up_ramp_matches_its_sequential_definition():
    rng = np.random.default_rng(3)
    for _ in range(300):
        n = int(rng.integers(1, 40))
        scale = rng.uniform(1.0, 50.0, n)
        trial = np.where(rng.random(n) < 0.8, scale / np.exp(rng.uniform(-0.5, 2.5, n)), scale)
        blended = rng.random(max(n - 1, 0)) < 0.85
        ramped = _ramped(scale, trial, blended)
        assert np.allclose(ramped, _ramped_in_sequence(scale, trial, blended), rtol=1e-12)
        gain = scale / ramped
        capped = blended & ((gain[1:] > 1.0) | (gain[:-1] > 1.0))
        # the property itself: across a blended corner no speed-up exceeds the ramp over its neighbour's
        assert (gain[1:][capped] <= np.maximum(gain[:-1][capped], 1.0) * REFINE_RAMP * (1 + 1e-12)).all()
        assert (gain[:-1][capped] <= np.maximum(gain[1:][capped], 1.0) * REFINE_RAMP * (1 + 1e-12)).all()
        assert (ramped >= np.minimum(trial, scale) * (1 - 1e-12)).all()  # never sped beyond what was asked


def _circle_in_angles(steps: int, z: float) -> list[str]:
    """A 30 mm circle on head-bc at B20 whose C turns 0 -> 360 (a post's TCP program in angles)."""
    return [f"G1 X{30 * np.cos(2 * np.pi * k / steps):.4f} Y{30 * np.sin(2 * np.pi * k / steps):.4f} Z{z:g} "
            f"B20 C{360 * k / steps:.4f}" + (" F3000" if k == 0 else "") for k in range(steps + 1)]


def _cutting_times(result, depth: float = 0.5) -> list[float]:
    """Durations (s) of the runs of samples with the tool tip below ``depth`` mm."""
    cut = np.concatenate([[0], (result.trajectory.tip[:, 2] < depth).astype(int), [0]])
    edges = np.flatnonzero(np.diff(cut))
    return [float(result.trajectory.t[b - 1] - result.trajectory.t[a]) for a, b in zip(edges[::2], edges[1::2])]


def test_an_unwind_between_two_circles_leaves_them_near_their_own_speed(tmp_path):
    """Two circles of 72 chords in angles with a retract, a rapid unwind G0 C0 (C back through
    360 deg, 24 chords along the joint path) and a return between them, one planning window:
    each circle cuts within 1.35x the time of the same circle planned alone (1.24x). Before the
    speed-up ramp every trial failed where the unwind's sped-up chords met its end chords (C jerk
    2.3x over) and the circles ran at their rest-to-rest feeds: 13.2 s against 5.3 s alone."""
    machine = load_machine("head-bc")
    options = PlanOptions.for_machine(machine)
    start = ["G21 G90 G94", "G0 X30 Y0 Z50 B20 C0", "G0 Z5"]
    alone = start + _circle_in_angles(72, 0) + ["G0 Z50"]
    both = start + _circle_in_angles(72, 0) + ["G0 Z50", "G0 C0", "G0 X30 Y0 Z5"] + _circle_in_angles(72, -1) \
        + ["G0 Z50"]
    programs = [parse_program(write_program(tmp_path, "\n".join(text) + "\n", f"{name}.nc"), machine)
                for name, text in (("alone", alone), ("both", both))]
    one, two = (plan_program(p, machine, options) for p in programs)
    (single,), circles = _cutting_times(one), _cutting_times(two)
    assert len(circles) == 2
    assert max(circles) < 1.35 * single
    c = np.degrees(two.trajectory.joints[:, machine.index("C")])
    wound = int(np.argmax(c > 359.9))  # the first circle's end; the unwind turns C back through its range
    assert wound > 0 and (np.abs(c[wound:]) < 1e-6).any() and c[-1] > 359.9
    assert_within_bounds(two.trajectory, programs[1], machine, options)
