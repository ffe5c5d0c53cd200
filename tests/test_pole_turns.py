"""Turning the free rotary axis at rest on a pole waypoint (fircnc.pole_turns)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SAMPLES, brute_force_axis_deviation, brute_force_tip_deviation, fd_ratios, write_program
from fircnc.engine import plan_program
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions
from fircnc.pole_turns import QUINTIC_ACCELERATION, QUINTIC_JERK, QUINTIC_VELOCITY, quintic_turn_time

# into the vertical of the A/C table 100 mm from the C axis, out of it a quarter turn of C later
INTO_THE_POLE = """G21 G90 G94
G1 X-100 Y20 Z0 I0.0998 J0 K0.995 F1800
X-98.5 Y20.3 I0 J0 K1
X-97 Y21 I0 J0.2 K0.98
X-90 Y25
M30
"""


def quintic_peaks(path, duration: float, points: int = 20001) -> np.ndarray:
    """Brute force: the joints' peak |q'|, |q''|, |q'''| (n, 3) along q(s(t)), s the quintic
    smoothstep over ``duration`` s, by finite differences."""
    t = np.linspace(0.0, duration, points)
    u = t / duration
    q = path(10 * u**3 - 15 * u**4 + 6 * u**5)
    dt = t[1] - t[0]
    d1 = np.diff(q, axis=0) / dt
    d2 = np.diff(d1, axis=0) / dt
    d3 = np.diff(d2, axis=0) / dt
    return np.stack([np.abs(d).max(axis=0) for d in (d1, d2, d3)], axis=1)


def test_quintic_peak_constants():
    u = np.linspace(0.0, 1.0, 200001)
    assert np.max(30 * u**2 - 60 * u**3 + 30 * u**4) == pytest.approx(QUINTIC_VELOCITY, rel=1e-9)
    assert np.max(np.abs(60 * u - 180 * u**2 + 120 * u**3)) == pytest.approx(QUINTIC_ACCELERATION, rel=1e-6)
    assert np.max(np.abs(60 - 360 * u + 360 * u**2)) == pytest.approx(QUINTIC_JERK, rel=1e-9)


@pytest.mark.parametrize("linear", [(30.0, 500.0, 10000.0), (30.0, 1.0, 10000.0), (30.0, 500.0, 0.05)],
                         ids=["velocity", "acceleration", "jerk"])
@pytest.mark.parametrize("radius", [0.0, 20.0, 150.0])
def test_quintic_turn_time_keeps_every_joint_within_its_limits(radius, linear):
    """A rotary joint turning 2 rad while two linear joints follow a circle of ``radius`` mm,
    with the linear joints' velocity, acceleration or jerk binding: at the computed time no
    joint exceeds a limit (brute force), and it is at most 1.5x the shortest time that keeps
    them all within (bisection): the chain-rule bound is not looser."""
    turn = 2.0
    limits = np.array([linear, linear, (5.0, 50.0, 1000.0)])

    def path(s):
        angle = turn * np.asarray(s)
        return np.stack([radius * np.cos(angle), radius * np.sin(angle), angle], axis=1)

    s = np.linspace(0.0, 1.0, 4001)
    q = path(s)
    ds = s[1] - s[0]
    derivs = [np.abs(np.diff(q, n, axis=0) / ds**n).max(axis=0) for n in (1, 2, 3)]
    duration = quintic_turn_time(*derivs, limits)
    assert (quintic_peaks(path, duration) / limits).max() <= 1.0 + 1e-3
    low, high = 0.0, duration  # brute force: the shortest quintic turn within every limit
    for _ in range(30):
        middle = 0.5 * (low + high)
        low, high = (low, middle) if (quintic_peaks(path, middle, 4001) / limits).max() <= 1.0 else (middle, high)
    assert duration <= 1.5 * high


def test_a_turn_at_rest_on_the_pole_is_faster_and_within_bounds(tmp_path):
    """Without the turn at rest the feed scaling slows both moves until C's quarter turn (and
    X, Y following it 100 mm from the axis) fits the path inside the singular cone."""
    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, INTO_THE_POLE), machine)
    options = PlanOptions.for_machine(machine)
    turned = plan_program(program, machine, options)
    slowed = plan_program(program, machine, PlanOptions.for_machine(machine, pole_turns=False))
    assert turned.plan.duration < 0.5 * slowed.plan.duration
    assert turned.plan.overlap[0] <= 0.0  # an exact stop on the pole waypoint
    traj = turned.trajectory
    assert fd_ratios(traj.joints * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6
    assert brute_force_tip_deviation(traj.tip, program.tip).max() <= options.position_tolerance + 1e-9
    assert brute_force_axis_deviation(traj.tip, traj.axis, program.tip, program.axis).max() \
        <= options.orientation_tolerance + 1e-6


def test_g61_near_the_pole_keeps_the_path_tolerance(tmp_path):
    """Under G61 the samples between exact stops were held to a zero orientation tolerance, so
    the free axis bridged near the pole (which tilts the tool by up to the cone) could never
    pass: "did not meet the tolerances and limits in 60 passes". G61 stops at the corners; the
    path keeps its tolerance."""
    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, "G61\n" + (SAMPLES / "near-pole.nc").read_text()), machine)
    options = PlanOptions.for_machine(machine)
    result = plan_program(program, machine, options)
    assert (result.plan.overlap <= 0.0).all()
    traj = result.trajectory
    assert fd_ratios(traj.joints * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6
    assert brute_force_axis_deviation(traj.tip, traj.axis, program.tip, program.axis).max() \
        <= options.orientation_tolerance + 1e-6


def test_the_command_line_counts_the_turns_and_can_switch_them_off(tmp_path):
    import re

    from click.testing import CliRunner

    from fircnc.cli import main

    program = write_program(tmp_path, INTO_THE_POLE)
    cycles = []
    for flag in ("--pole-turns", "--no-pole-turns"):
        result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(tmp_path / f"{flag}.csv"), flag])
        assert result.exit_code == 0, result.output
        turned = "1 to turn the free rotary axis at rest on a pole" in result.output
        assert turned == (flag == "--pole-turns")
        cycles.append(float(re.search(r"cycle\s+([0-9.]+) s", result.output).group(1)))
    assert cycles[0] < 0.5 * cycles[1]


def test_a_stop_inside_the_cone_between_two_near_passes_of_the_pole_plans():
    """tests/data/trunnion-ac-pole-stop-wind.nc (found by the property test): the tool axis passes
    0.07 deg from the pole into a waypoint 0.57 deg off it (a turn at rest there) and leaves it
    passing 0.45 deg from the pole, so C spins fast just outside the cone. The bridge across the
    turn continued that speed over the whole run and wound C 43 turns; slowing the feed never
    helped, and the exact-stop plan grew to 48 million samples (24 GB, then a one-line error).
    It now plans, every sample within the tolerances and joint limits (brute force)."""
    from pathlib import Path

    machine = load_machine("trunnion-ac")
    program = parse_program(Path(__file__).parent / "data" / "trunnion-ac-pole-stop-wind.nc", machine)
    options = PlanOptions.for_machine(machine, tolerance_mode="corner", window=2)
    result = plan_program(program, machine, options)
    traj = result.trajectory
    assert result.plan.duration < 1000.0  # 202 s, against about 48,000 s before
    assert fd_ratios(traj.joints * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6
    assert brute_force_tip_deviation(traj.tip, program.tip).max() <= options.position_tolerance + 1e-9
    axis_error = brute_force_axis_deviation(traj.tip, traj.axis, program.tip, program.axis)
    assert axis_error.max() <= options.orientation_tolerance + 1e-6
