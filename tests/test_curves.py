"""Smooth curves of short moves at tight tolerances: the feed lowered, not the corners stopped.

On a curve of moves much shorter than the filters' reach, the pulses overlap by the whole filter
delay and the FIR chain acts as a moving average of the programmed motion: on a circle of radius
R at speed v it pulls the tool tip inward by R (1 - E[cos(w tau)]) = v^2 sigma^2 / (2 R) to first
order (w = v / R; tau the kernel's time, variance sigma^2 = (T1^2 + T2^2) / 12 for two boxes), and
a tool axis tilted by beta and turning with the tip off its programmed direction by
sin(beta) cos(beta) w^2 sigma^2 / 2. A tolerance tighter than that is met at the feed where the
pull-in equals it; shortening the blends instead turns the pulse train into stops (the old repair:
about 8x slower here).
"""

from dataclasses import replace

import numpy as np
import pytest

from conftest import assert_within_bounds, write_program
from fircnc.engine import plan_program
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions, plan_window
from fircnc.programs import moves_to_gcode

RADIUS = 5.0  # mm
CHORD = 0.1  # mm
FEED = 1200  # mm/min: 20 mm/s


def circle_program(tilt: float, radial_axis: bool) -> tuple[str, float]:
    """A half circle of CHORD-long moves at FEED; the tool axis tilted by ``tilt`` rad towards
    +X (constant) or, with ``radial_axis``, towards the tip's radial direction (turning with it).
    Returns the program text and the path length, mm."""
    n = int(round(np.pi * RADIUS / CHORD))
    phi = np.linspace(0.0, np.pi, n + 1)
    tip = np.column_stack([RADIUS * np.cos(phi), RADIUS * np.sin(phi), np.zeros(n + 1)])
    azimuth = phi if radial_axis else np.zeros(n + 1)
    axis = np.column_stack([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth),
                            np.full(n + 1, np.cos(tilt))])
    length = float(np.linalg.norm(np.diff(tip, axis=0), axis=1).sum())
    return "\n".join(moves_to_gcode(tip, axis, FEED, rapid_first=False)) + "\n", length


def _plan(tmp_path, text, **options):
    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, text), machine)
    opts = PlanOptions.for_machine(machine, **options)
    return plan_window(program, machine, opts), program, machine, opts


def _kernel_variance(opts: PlanOptions) -> float:
    return float(sum(d * d for d in opts.fir_delays)) / 12.0


@pytest.mark.parametrize("tolerance", [0.01, 0.002])
def test_a_circle_of_short_moves_at_a_tight_position_tolerance_runs_at_the_pull_in_feed(tmp_path, tolerance):
    text, length = circle_program(0.3, radial_axis=False)
    planned, program, machine, opts = _plan(tmp_path, text, position_tolerance=tolerance)
    assert_within_bounds(planned.trajectory, program, machine, opts)
    sigma2 = _kernel_variance(opts)
    pull_in = (FEED / 60.0) ** 2 * sigma2 / (2.0 * RADIUS)
    assert pull_in > 2.0 * tolerance  # the programmed feed is out of tolerance: the feed must come down
    speed = np.sqrt(2.0 * RADIUS * tolerance / sigma2)  # where the pull-in is the tolerance
    model = length / speed + sum(opts.fir_delays)  # one pulse at that speed through the chain
    assert planned.plan.duration <= 1.15 * model, (planned.plan.duration, model)
    # and no faster than the model allows by much: the measured errors are the pull-in's
    assert planned.plan.duration >= 0.8 * length / speed


def test_a_circle_with_a_turning_tool_axis_at_a_tight_angle_tolerance_runs_at_the_pull_in_feed(tmp_path):
    tilt, tolerance = 0.2, 0.0005
    text, length = circle_program(tilt, radial_axis=True)
    planned, program, machine, opts = _plan(tmp_path, text, orientation_tolerance=tolerance)
    assert_within_bounds(planned.trajectory, program, machine, opts)
    sigma2 = _kernel_variance(opts)
    turn = np.sin(tilt) * np.cos(tilt) * sigma2 / 2.0  # the axis error per (rad/s)^2 of turning
    assert turn * (FEED / 60.0 / RADIUS) ** 2 > 2.0 * tolerance
    speed = RADIUS * np.sqrt(tolerance / turn)
    model = length / speed + sum(opts.fir_delays)
    assert planned.plan.duration <= 1.15 * model, (planned.plan.duration, model)
    assert planned.plan.duration >= 0.8 * length / speed


def test_a_curve_planned_in_windows_runs_as_in_one(tmp_path):
    """At a window's seam its first moves blend with committed ones that the last window slowed
    for the curve: a sample there lowers the feed of the new moves under way, as inside a window.
    (Counted out of the feed cut while committed moves were under way, the seams' corners were
    shortened instead, into stops: a 3,000-move spiral at 0.01 mm ran 7.7 % slower in windows of
    400 moves than in one, 30 % in windows of 100.)"""
    text, _ = circle_program(0.3, radial_axis=False)
    whole, program, machine, opts = _plan(tmp_path, text, position_tolerance=0.01)
    in_windows = plan_program(program, machine, replace(opts, window=40))
    assert in_windows.windows >= 3
    assert in_windows.plan.duration <= 1.01 * whole.plan.duration, (in_windows.plan.duration, whole.plan.duration)
    assert_within_bounds(in_windows.trajectory, program, machine, opts)
