"""Turning the free rotary axis at rest on a pole waypoint (fircnc.pole_turns)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import SAMPLES, assert_within_bounds, fd_ratios, write_program
from fircnc.engine import plan_program
from fircnc.gcode import parse_program
from fircnc.kinematics import forward_kinematics
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions
from fircnc.pole_turns import (QUINTIC_ACCELERATION, QUINTIC_JERK, QUINTIC_VELOCITY, pole_turn_dwells,
                               quintic_turn_time, start_turn)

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
    assert_within_bounds(traj, program, machine, options)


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
    assert_within_bounds(traj, program, machine, options)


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
    assert result.plan.duration < 150.0  # 121.7 s (202 s before the long bridge's edge acceleration was bounded; 48,000 s at first)
    assert_within_bounds(traj, program, machine, options)


def test_a_turn_at_rest_on_a_run_of_waypoints_inside_the_cone_rescues_a_collapsed_feed():
    """tests/data/trunnion-ac-pole-run-turn.nc (a random program, shrunk): the tool axis stops on
    the pole (waypoint 4), then 0.85 deg beside it, still inside the cone (waypoint 5), then
    leaves; C must turn about 40 deg with X and Y following it 220 mm from the table axes. Only
    single pole waypoints were turned at rest, and the estimate (slowing the moves, 28 s, against
    a 15 s turn) says not to; the feed scaling then slowed the last move 10^6 x ("the joint
    limits would need the feed cut to 5.6e-05 % of programmed"). The run of both waypoints now
    qualifies (turned at rest on its first), and where the feed collapses the window is planned
    again with every turn that does not fit the cone's path taken at rest: it plans, every sample
    within the limits and tolerances (brute force). Needs both that and the exact-stop scaling's
    measurement in sequence of a near-pole move that does not answer alone (checked). Since a move
    measured alone is at rest on both sides, the feed no longer collapses without the turn: it
    crawls (the last move 77,000x slow, 60 s of sampling for a 805 s cycle with --fixed-filters);
    a move slowed over 100x next to a declined turn, in a plan over 100 s, gives that try up for
    the turn's first (FeedCrawl), as the collapse did."""
    from pathlib import Path

    from fircnc.planner import TURN_GAIN, FirChain

    machine = load_machine("trunnion-ac")
    program = parse_program(Path(__file__).parent / "data" / "trunnion-ac-pole-run-turn.nc", machine)
    options = PlanOptions.for_machine(machine, tolerance_mode="corner")
    cone = options.cone(np.full(program.move_count + 1, options.orientation_tolerance))
    delay = FirChain(options.fir_delays).total_delay
    assert not pole_turn_dwells(program, machine, cone, options.tool_offset, delay, gain=TURN_GAIN).any()
    every = pole_turn_dwells(program, machine, cone, options.tool_offset, delay, gain=0.0)
    assert np.flatnonzero(every).tolist() == [3]  # at the end of move 3: the pole waypoint 4
    result = plan_program(program, machine, options)
    assert result.plan.overlap[3] <= 0.0  # an exact stop there, and the turn at rest after it
    assert result.plan.start[4] - result.plan.end[3] >= every[3] - 1e-9
    assert_within_bounds(result.trajectory, program, machine, options)


_VECTOR_START = """G21 G90 G94
G0 X5 Y-3 Z2 I0 J0 K1
G1 X15 Y-3 Z2 I{i:.17g} J{j:.17g} K{k:.17g} F1500
X25 Y2 Z2
X35 Y2 Z2
"""


@pytest.mark.parametrize("c_deg", [5.0, -120.0])
def test_programmed_angles_at_a_vertical_start_are_where_the_motion_starts(tmp_path, c_deg):
    """``G0 A0 C0`` on a vertical tool, then a move given as a tool vector: the trajectory starts
    at A0 C0 (not at the C the first tilting move needs), turns C at rest with the tool tip on
    the first point and the tool axis vertical, within every joint limit, and then runs exactly
    the plan of the same program given as tool vectors throughout (whose start has no
    programmed C), later by the turn's time. (Given as rotary angles, the move turns A and C
    together from A0 C0: no turn at rest, see test_a_tilting_move_in_angles_turns_c_with_a.)"""
    machine = load_machine("trunnion-ac")
    options = PlanOptions.for_machine(machine)
    fk_axis = forward_kinematics(machine, np.radians([[0, 0, 0, 10.0, c_deg]]))[1][0]
    vector = write_program(tmp_path, _VECTOR_START.format(i=fk_axis[0], j=fk_axis[1], k=fk_axis[2]), "vector.nc")
    angles = write_program(tmp_path, "G21 G90 G94\nG0 X5 Y-3 Z2 A0 C0\n" + _VECTOR_START.split("\n", 2)[2].format(
        i=fk_axis[0], j=fk_axis[1], k=fk_axis[2]), "angles.nc")
    program = parse_program(angles, machine)
    assert np.allclose(program.axis[1], fk_axis, atol=1e-9) and np.allclose(program.start_joints, 0.0)
    by_vector = plan_program(parse_program(vector, machine), machine, options)
    by_angles = plan_program(program, machine, options)
    joints = by_angles.trajectory.joints
    n = len(joints) - len(by_vector.trajectory.joints)
    planned_c = by_vector.trajectory.joints[0, 4]
    assert abs(planned_c) > np.radians(1.0)  # the vector form starts elsewhere: there is a turn
    assert n > 0 and np.allclose(joints[0, 3:], 0.0, atol=1e-12)
    assert np.allclose(joints[n:], by_vector.trajectory.joints, rtol=0, atol=1e-12)
    assert np.allclose(by_angles.trajectory.t[n:] - n / options.servo_rate, by_vector.trajectory.t, atol=1e-12)
    assert by_angles.plan.duration == pytest.approx(by_vector.plan.duration + n / options.servo_rate, abs=1e-9)
    turn_tip, turn_axis = forward_kinematics(machine, joints[:n + 1])
    assert np.abs(turn_tip - program.tip[0]).max() < 1e-9
    assert np.abs(turn_axis - [0.0, 0.0, 1.0]).max() < 1e-12
    assert np.all(np.diff(joints[:n + 1, 4]) * np.sign(planned_c) >= -1e-12)  # one way, no overshoot
    from fircnc.pipeline import interpolate

    cycle = next(line for line in interpolate(angles, machine).summary.lines() if line.startswith("cycle"))
    assert f"the first {n / options.servo_rate:.3f} s turning the free rotary axis at rest" in cycle
    padded = np.concatenate([np.repeat(joints[:1], 3, axis=0), joints])  # at rest before the start
    assert fd_ratios(padded * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6
    assert_within_bounds(by_angles.trajectory, program, machine, options)


@pytest.mark.parametrize("c_deg", [5.0, -120.0])
def test_a_tilting_move_in_angles_turns_c_with_a(tmp_path, c_deg):
    """``G0 A0 C0`` then ``G1 A10 C..``: the rotary joints turn together along the move (chords
    along the joint path), so C runs one way from the programmed C0 to the programmed C, and the
    turn at rest at the start is only the bridge's (the free axis inside the cones around the
    vertical), shorter than the turn the same move given as a tool vector needs (before, the
    move in angles kept only its end's tool vector: the whole turn); within bounds (brute force)."""
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-ac")
    angles = write_program(tmp_path, f"G21 G90 G94\nG0 X5 Y-3 Z2 A0 C0\nG1 X15 A10 C{c_deg:g} F1500\n"
                                     f"X25 Y2\nX35\n", "angles.nc")
    fk_axis = forward_kinematics(machine, np.radians([[0, 0, 0, 10.0, c_deg]]))[1][0]
    vector = write_program(tmp_path, "G21 G90 G94\nG0 X5 Y-3 Z2 A0 C0\n" + _VECTOR_START.split("\n", 2)[2].format(
        i=fk_axis[0], j=fk_axis[1], k=fk_axis[2]), "vector.nc")
    it = interpolate(angles, machine)
    c = np.degrees(it.trajectory.joints[:, 4])
    assert abs(c[0]) < 1e-9 and abs(c[-1] - c_deg) < 1e-6 and np.all(np.diff(c) * np.sign(c_deg) >= -1e-9)
    assert 0.0 <= it.summary.start_turn < interpolate(vector, machine).summary.start_turn
    assert_within_bounds(it.trajectory, it.program, machine, it.options)


def test_start_turn_only_for_the_free_axis_of_a_singular_pose():
    """No turn where the programmed pose is not singular (the two branches are different tool
    poses), where the joints already agree, or where more than the free axis differs."""
    machine = load_machine("trunnion-ac")
    tip = np.array([5.0, 0.0, 2.0])
    tilted = np.array([0, 0, 0, 0.3, 0.2])
    assert start_turn(machine, tip, tilted, tilted + [0, 0, 0, 0, 0.5], 1000.0).shape == (0, 5)
    vertical = np.zeros(5)
    assert start_turn(machine, tip, vertical, vertical, 1000.0).shape == (0, 5)
    assert start_turn(machine, tip, vertical, np.array([0, 0, 0, 0.1, 0.5]), 1000.0).shape == (0, 5)
    turn = start_turn(machine, tip, vertical, np.array([0, 0, 0, 0, 0.5]), 1000.0)
    assert len(turn) > 1 and turn[0, 4] == 0.0 and 0.0 < turn[-1, 4] < 0.5


def test_programmed_angles_on_a_tilted_first_point_choose_the_branch(tmp_path):
    """A-20 C180 and A20 C0 are the same tool axis on an A/C table: the motion starts on the
    programmed one, without a turn (the home position would pick A20 C0)."""
    machine = load_machine("trunnion-ac")
    options = PlanOptions.for_machine(machine)
    path = write_program(tmp_path, "G21 G90 G94\nG0 X5 Y-3 Z2 A-20 C180\nG1 X15 A-25 F1500\nX25 Y2\n")
    program = parse_program(path, machine)
    result = plan_program(program, machine, options)
    assert np.allclose(np.degrees(result.trajectory.joints[0, 3:]), [-20.0, 180.0], atol=1e-9)
    assert result.trajectory.t[0] == 0.0 and result.plan.start[0] == 0.0  # no turn at rest
    home_start = plan_program(replace(program, start_joints=None), machine, options)
    assert np.allclose(np.degrees(home_start.trajectory.joints[0, 3:]), [20.0, 0.0], atol=1e-9)
    assert_within_bounds(result.trajectory, program, machine, options)


def test_a_turn_at_rest_over_a_limit_is_taken_longer():
    """tests/data/mixed-bc-turn-at-rest-over.nc (8 moves cut from a random program the fuzz
    found): the tool axis stops on the pole and leaves it 13 deg round, so C turns at rest for the
    estimated 9.0 s; the bridge turns it in its own shape over the dwell and X ran 0.5 % over its
    velocity limit while no move was under way, which no feed cut or shorter blend reaches ("did
    not meet the tolerances and limits in 60 passes"). The window is planned again with the turns
    at rest 1.5 times longer: every sample within the limits and tolerances (brute force)."""
    from fircnc.pole_turns import pole_turn_costs

    machine = load_machine("mixed-bc")
    options = PlanOptions.for_machine(machine, tolerance_mode="contour")
    program = parse_program(SAMPLES.parent / "tests" / "data" / "mixed-bc-turn-at-rest-over.nc", machine)
    need = pole_turn_costs(program, machine, options.cone(np.array([options.orientation_tolerance])),
                           options.tool_offset).need
    assert need[3] > 5.0 and np.count_nonzero(need) == 1
    result = plan_program(program, machine, options)
    plan = result.plan
    rest = plan.start[4] - (plan.start[3] + plan.pulse[3] + plan.move_delays[3].sum())
    assert rest >= 1.5 * need[3] - 1e-9
    assert_within_bounds(result.trajectory, program, machine, options)


def test_a_feed_that_does_not_answer_is_given_up_for_the_turns_at_rest(monkeypatch):
    """tests/data/trunnion-bc-offset-feed-unanswered.nc (a random program the fuzz found), with
    3-move windows: in one window a move stays 4.2 times over a limit however far the exact-stop
    feed scaling slows it (a bridged free axis), and the scaling slowed it 60,000 times, sampling
    plans of up to 3.7 million ticks (66 s), before the window was planned again with every pole
    turn at rest, which plans it. The scaling now gives up after a 50x slow-down that the ratio
    does not answer, and that re-plan comes first: no plan sampled in the scaling is over 300,000
    ticks, and every sample is within bounds (brute force)."""
    import fircnc.window as window

    longest = []
    sample = window.Window.run

    def measured_run(self, plan, scale, *args, **kwargs):
        longest.append((plan.duration - plan.start[0]) * self.options.servo_rate)
        return sample(self, plan, scale, *args, **kwargs)

    monkeypatch.setattr(window.Window, "run", measured_run)
    machine = load_machine("trunnion-bc-offset")
    options = PlanOptions.for_machine(machine, tolerance_mode="contour", window=3)
    program = parse_program(SAMPLES.parent / "tests" / "data" / "trunnion-bc-offset-feed-unanswered.nc", machine)
    result = plan_program(program, machine, options)
    assert max(longest) < 300_000
    assert_within_bounds(result.trajectory, program, machine, options)


def test_programmed_angles_beside_a_singularity_are_where_the_motion_starts(tmp_path):
    """``G0 B0.5 C0`` on trunnion-bc-offset: a tool axis 0.5 deg from the vertical, inside the
    cone where the free C axis is bridged. The motion starts at the programmed B0.5 C0 (it began
    at C-5.5 deg before, a jump at t = 0, as B differed too and only a turn of the free axis
    alone was made) and both axes turn at rest, the tool tip held on the first point and the
    tool axis within twice the cone of the programmed one, within every joint limit."""
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-bc-offset")
    path = write_program(tmp_path, "G21 G90 G94\nG0 X0 Y0 Z5 B0.5 C0\nG1 Z0 F1500\nG1 X3 Y1 Z0.2 B2 C-40\n"
                                   "G1 X6 Y1 Z0 B6 C-60\nX9 Y3 B10 C-70\n")
    it = interpolate(path, machine)
    joints, options = it.trajectory.joints, it.options
    np.testing.assert_allclose(joints[0, 3:], np.radians([0.5, 0.0]), atol=1e-12)
    n = int(round(it.summary.start_turn * options.servo_rate))
    assert n > 1
    tip, axis = forward_kinematics(machine, joints[:n])
    assert np.abs(tip - it.program.tip[0]).max() < 1e-9
    cone = options.cone(np.array([options.orientation_tolerance]))
    assert np.arccos(np.clip(axis @ it.program.axis[0], -1, 1)).max() <= 2 * cone + 1e-9
    padded = np.concatenate([np.repeat(joints[:1], 3, axis=0), joints])  # at rest before the start
    assert fd_ratios(padded * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6
    assert_within_bounds(it.trajectory, it.program, machine, options)


def test_no_start_turn_through_the_pole_between_branches(tmp_path):
    """``G0 A-2.237 C20.214`` (0.039 rad from the vertical, inside the bridge's reach) where the
    planned motion starts on the other branch (A+2.2, C turned 180 deg): turning both axes at
    rest would sweep the tool axis through the vertical, 0.039 rad from the programmed one, over
    the 0.03 rad tolerance (a random program in angles, found out of bounds by the brute-force
    checker). The turn is made only where its tool axis stays within twice the cone; the
    program plans within bounds."""
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-ac")
    path = write_program(tmp_path, "G21 G90 G94\nG0 X0 Y0 Z5 A-2.237 C20.214\nG1 Z0 F600\n"
                                   "G1 X0.1288 Y0.2554 Z4.9737 A-3.074 C18.901\n"
                                   "G1 X0.6879 Y3.0232 Z5.3860 A-3.324 C22.576\nG0 Z25.3860\nG0 C382.576\n"
                                   "G1 Z5.3860\nG1 X0.5604 Y3.3519 Z5.3720 A-4.001 C382.670\n"
                                   "G1 X0.1352 Y-3.4559 Z5.8178 A-4.273 C380.756\nG0 Z25.8178\nG0 A-30 C400\n"
                                   "G1 Z5.8178\nG1 X0.1136 Y-3.4927 Z5.8247 A-30 C400\n")
    it = interpolate(path, machine)
    assert_within_bounds(it.trajectory, it.program, machine, it.options)


def test_programmed_branch_kept_when_its_path_ends_at_the_end_of_a_range(tmp_path):
    """A circle on head-bc at B20 whose C turns 0 -> 360 (the end of C's range): the motion
    starts at the programmed C0 B20 and ends at C360. The old solution order ranked the rounding
    excess of 5.7e-13 rad at C360 above the distance from the programmed start, and ran the
    circle on the other solution, C-180 B-20 -> C180, with no turn to it."""
    machine = load_machine("head-bc")
    options = PlanOptions.for_machine(machine)
    steps = 72
    blocks = [f"X{30 * np.cos(2 * np.pi * k / steps):.4f} Y{30 * np.sin(2 * np.pi * k / steps):.4f} "
              f"B20 C{360 * k / steps:.4f}" for k in range(1, steps + 1)]
    path = write_program(tmp_path, "G21 G90 G94\nG0 X30 Y0 Z50 B20 C0\nG0 Z5\nG1 Z0 F3000\n"
                         + "\n".join(blocks) + "\nG0 Z50\n")
    program = parse_program(path, machine)
    result = plan_program(program, machine, options)
    c, b = (np.degrees(result.trajectory.joints[:, machine.index(name)]) for name in ("C", "B"))
    assert abs(c[0]) < 1e-9 and abs(b[0] - 20.0) < 1e-9
    assert abs(c[-1] - 360.0) < 1e-9 and abs(b[-1] - 20.0) < 1e-6
    assert c.min() > -1e-6 and abs(b - 20.0).max() < 1.0  # on the programmed solution all the way
    assert_within_bounds(result.trajectory, program, machine, options)
