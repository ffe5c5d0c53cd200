"""Speeding up again the moves the measured repair cut deeper than their limits need."""

import numpy as np
import pytest

from conftest import assert_within_bounds, write_program
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions, plan_window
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
