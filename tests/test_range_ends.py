"""A limited rotary axis programmed at the end of its range while the other turns: the chords
of its joint path and the blends between them stay inside the range."""

from pathlib import Path

import numpy as np
import pytest

from conftest import MACHINE_FILES, assert_within_bounds, write_program
from fircnc.engine import plan_program
from fircnc.gcode import parse_program
from fircnc.rotary_chords import ROTARY_CHORD_TOLERANCE
from fircnc.kinematics import forward_kinematics, inverse_kinematics
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions

MACHINES = {p.stem: load_machine(p) for p in MACHINE_FILES}


def _range_end_cases():
    """(machine, limited axis, range end in deg, other axis) for every limited rotary axis of
    every bundled machine, at each finite end of its range."""
    out = []
    for name, machine in MACHINES.items():
        rot = [j for j in machine.joints if j.is_rotary]
        low, high = machine.ranges()
        for joint in rot:
            other = next(j for j in rot if j is not joint)
            col = machine.index(joint.name)
            for end in (low[col], high[col]):
                if np.isfinite(end):
                    out.append((name, joint.name, round(float(np.degrees(end)), 6), other.name))
    return out


CASES = _range_end_cases()


def _program_at(limited: str, end: float, other: str, steps: int = 6, step: float = 10.0) -> str:
    """The limited axis held at ``end`` while the other turns by ``step`` deg a move, the tip
    moving 1 mm a move, between two moves that leave the range end."""
    inside = end - np.sign(end) * 30.0
    lines = ["G21 G90 G94", f"G0 X0 Y0 Z20 {limited}{inside:g} {other}0", f"G1 X1 {limited}{end:g} F1200"]
    lines += [f"X{2 + k} Y{k % 2} {other}{step * (k + 1):g}" for k in range(steps)]
    lines += [f"X{3 + steps} {limited}{inside:g}"]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("step", [10.0, 1.0])  # 1 deg: one chord without the kinematics, as CAM steps are
@pytest.mark.parametrize("name,limited,end,other", CASES)
def test_chords_at_a_range_end_stay_inside_it_and_near_the_joint_path(tmp_path, name, limited, end, other, step):
    """Brute force along every chord's great circle (the planner's interpolation of P and Q,
    inverse kinematics continued from the chord's start): the limited axis within its range; and
    the chords' tool axes within the chord tolerance (x 1.01) of the joint path's at the same
    parameter. On a cone wider than 90 deg the chords between the programmed angles bulged past
    the end (A: 120.0105 deg at A120 on trunnion-ac, exact stop)."""
    machine = MACHINES[name]
    program = parse_program(write_program(tmp_path, _program_at(limited, end, other, step=step)), machine)
    low, high = machine.ranges()
    lines = program.lines
    col, oth = machine.index(limited), machine.index(other)
    held = np.flatnonzero((lines[1:] >= 4) & (lines[1:] <= 9))  # the moves of the blocks at the range end
    u = np.linspace(0.0, 1.0, 201)[:, None]
    start = np.zeros(len(machine.joints))
    start[col], start[oth] = np.radians(end), 0.0
    for k in held:
        a, b = program.axis[k], program.axis[k + 1]
        axes = (1.0 - u) * a + u * b
        tips = (1.0 - u) * program.tip[k] + u * program.tip[k + 1]
        q = inverse_kinematics(machine, tips, axes / np.linalg.norm(axes, axis=1)[:, None], start=start)
        assert (q[:, col] >= low[col] - 1e-9).all() and (q[:, col] <= high[col] + 1e-9).all()
        start = q[-1]
    # the joint path: the programmed angles turning together linearly, block by block
    for block in range(6):  # line 4 + block turns the other axis from block to block + 1 steps
        moves = np.flatnonzero(lines[1:] == 4 + block)
        before = np.zeros(len(machine.joints))
        before[col] = np.radians(end)
        before[oth] = np.radians(step * block)
        after = before.copy()
        after[oth] += np.radians(step)
        s = np.linspace(0.0, 1.0, len(moves) * 40 + 1)
        path = forward_kinematics(machine, before + s[:, None] * (after - before))[1]
        chord_s = (np.arange(len(s)) / 40.0)
        k = np.minimum(chord_s.astype(int), len(moves) - 1)
        f = (chord_s - k)[:, None]
        chord = (1.0 - f) * program.axis[moves[k]] + f * program.axis[moves[k] + 1]
        chord /= np.linalg.norm(chord, axis=1)[:, None]
        angle = np.arccos(np.clip((chord * path).sum(axis=1), -1.0, 1.0))
        assert angle.max() <= 1.01 * ROTARY_CHORD_TOLERANCE


@pytest.mark.parametrize("mode", ["contour", "corner"])
def test_a_cut_at_the_range_end_is_blended_inside_the_range(tmp_path, mode):
    """A120 (trunnion-ac's end) held over 12 moves while C turns 120 deg: the blends cut the
    tool axis's corners outwards, 0.08 deg past the end (a one-line range error before); the
    corners near it are now shortened until every sample is inside; nearly all stay blended, and
    the cycle is at least 15 % shorter than the exact stop's (own filters)."""
    machine = MACHINES["trunnion-ac"]
    path = write_program(tmp_path, _program_at("A", 120.0, "C", steps=12))
    program = parse_program(path, machine)
    options = PlanOptions.for_machine(machine, tolerance_mode=mode)
    result = plan_program(program, machine, options)
    assert np.degrees(result.trajectory.joints[:, machine.index("A")]).max() <= 120.0 + 1e-7
    stopped = plan_program(program, machine, PlanOptions.for_machine(machine, position_tolerance=0.0,
                                                                      orientation_tolerance=0.0))
    assert result.plan.duration < 0.85 * stopped.plan.duration
    assert (result.plan.overlap > 0.0).mean() > 0.9  # blended, not stopped, at nearly every corner
    assert_within_bounds(result.trajectory, program, machine, options)


def test_an_endless_axis_at_a_range_end_of_the_other_takes_the_short_way(tmp_path):
    """A120 (its end) on trunnion-ac while the endless C goes 345 -> 355 -> 5 (+10 deg the short
    way, as a modulo axis): the move across 360 gets as many chords as the one before, and its
    chords' tool axes turn by 10 deg in all. The chords kept inside the range were laid out
    between the programmed C355 and C5, the long way: 192 chords round 350 deg."""
    machine = MACHINES["trunnion-ac"]
    text = "G21 G90 G94\nG0 X0 Y0 Z20 A90 C345\nG1 X1 A120 F1200\nX2 C355\nX3 C5\nX4 A90\n"
    program = parse_program(write_program(tmp_path, text), machine)
    lines = program.lines[1:]
    assert (lines == 5).sum() == (lines == 4).sum() > 1
    moves = np.flatnonzero(lines == 5)
    axes = program.axis[np.concatenate([moves, moves[-1:] + 1])]
    azimuth = np.unwrap(np.arctan2(axes[:, 0], -axes[:, 1]))
    assert abs(abs(azimuth[-1] - azimuth[0]) - np.radians(10.0)) < 1e-6
    assert (np.abs(np.diff(azimuth)) < np.radians(10.0)).all()


def test_an_unwind_at_the_range_end_and_a_move_beside_it_keep_inside():
    """A random posted program (fuzz, default window): B at its 95 deg end on mixed-bc, a rapid
    unwinding C 360 deg there, then a move to B94.995 with C turning 7 deg. The chords' inner
    ends were pulled in by 4x their excess, which from a programmed end at the range end took
    away only a quarter of it each time: after 8 pulls B still passed 95 deg by 5.8e-7 rad (a
    range error). The pulls now follow their answer, and the checked points keep inside by a
    share of the chord's bulge, since they miss its very top."""
    machine = load_machine("mixed-bc")
    program = parse_program(Path(__file__).parent / "data" / "mixed-bc-unwind-at-range-end.nc", machine)
    options = PlanOptions.for_machine(machine)
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)


def test_an_axis_held_at_its_range_end_through_the_pole_keeps_its_chords(tmp_path):
    """C held at its -360 deg end on head-bc while B tilts through the pole to -100 (a random
    posted program, shortened). At the pole C is only defined to rounding, so a fixed margin
    inside the range end (1e-6 rad) could not be met there: the chords were halved and pulled
    in to no end, and the pulled chords failed at the seam of 10-move windows ("joint C cannot
    continue"). The margin is now a share of each chord's bulge off its joint-space line, which
    is nothing where C is held."""
    machine = load_machine("head-bc")
    text = ("G21 G90 G94\nG0 X0 Y0 Z5 C9.548 B2.680\nG1 Z0 F600\nG1 X0 Y0 Z5 C-360 B2.680\n"
            "G1 X0 Y0 Z5 C-360 B-100\nM30\n")
    program = parse_program(write_program(tmp_path, text), machine)
    assert (program.move_lines == 5).sum() == 1  # one chord: C held, B along its line
    options = PlanOptions.for_machine(machine, window=10)
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)


def test_only_the_chords_that_pass_a_range_end_are_halved(tmp_path):
    """C held at nutating-45's 720 deg end while B sweeps 101.5 -> -200 deg through the pole: the
    chords' great circles pass C's end along much of the move, steeply beside the pole. Halving
    every chord of the move each time made 9,728 chords of 38 (a program of 10,000 moves that
    took 20 min and 5.6 GB to plan); now only those that pass the end are halved, so chords clear
    of it keep their length."""
    machine = load_machine("nutating-45")
    text = ("G21 G90 G94\nG0 X0 Y0 Z5 C700 B101.5\nG1 Z0 F3000\nG1 X0 Y0 Z5 C720 B101.5\n"
            "G1 X0 Y0 Z5 C720 B-200\nM30\n")
    program = parse_program(write_program(tmp_path, text), machine)
    moves = np.flatnonzero(program.move_lines == 5)
    b = np.degrees(inverse_kinematics(machine, program.tip, program.axis)[np.append(moves, moves[-1] + 1), 4])
    sweep = np.abs(np.diff(b))
    assert len(moves) < 9728 // 2
    assert sweep.max() > 16.0 * sweep.min()  # not one length for all
