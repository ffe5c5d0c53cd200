"""Runs of collinear moves with one tool axis planned as one move (fircnc.collinear)."""

import numpy as np
import pytest

from conftest import assert_within_bounds, write_program
from fircnc.collinear import MERGE_MOST_MM, MERGED, merge_collinear
from fircnc.engine import plan_program
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.pipeline import interpolate
from fircnc.planner import PlanOptions
from fircnc.programs import moves_to_gcode, zigzag_3p2


def _zigzag(step: float) -> str:
    """A 3+2 zigzag of 4 rows of 12 mm in moves of ``step`` mm."""
    tip, axis = zigzag_3p2(step, levels=1, rows=4, width=12.0)
    return "\n".join(moves_to_gcode(tip, axis, 2000.0)) + "\n"


def _distance_to_segment(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    s = np.clip((points - a) @ d / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * d), axis=1)


def test_a_zigzag_of_short_moves_plans_as_its_rows(tmp_path):
    """The rows in 0.1 mm moves: the same waypoints as the rows written as one move each, so
    the same plan (cycle to rounding), within bounds against the program as written; planned
    waypoint by waypoint (--keep-collinear) the cycle was 2.7x longer on a 30 mm zigzag."""
    machine = load_machine("trunnion-ac")
    fine = parse_program(write_program(tmp_path, _zigzag(0.1), "fine.nc"), machine)
    rows = parse_program(write_program(tmp_path, _zigzag(12.0), "rows.nc"), machine)
    options = PlanOptions.for_machine(machine)
    merged = merge_collinear(fine, options.position_tolerance, options.orientation_tolerance)
    assert merged.move_count == rows.move_count
    np.testing.assert_allclose(merged.tip, rows.tip, atol=1e-12)
    assert merged.counts[MERGED] == fine.move_count - rows.move_count
    result = plan_program(fine, machine, options)
    assert result.plan.duration == pytest.approx(plan_program(rows, machine, options).plan.duration, abs=1e-9)
    assert_within_bounds(result.trajectory, fine, machine, options)
    kept = plan_program(fine, machine, PlanOptions.for_machine(machine, merge_collinear=False))
    assert result.plan.duration < 0.9 * kept.plan.duration  # what merging is for


def test_a_rounded_diagonal_tightens_the_tolerance_by_its_offset(tmp_path):
    """A 45 degree line printed to 0.1 um in 0.37 mm moves, then a sharp corner: merged into one
    move; its tolerance (at the corner ending it) is the command line's less the largest distance
    of a dropped waypoint from the merged move (brute force), and the plan at 0.005 mm is within
    it against the program as written."""
    machine = load_machine("head-bc")
    k = np.arange(0, 28)
    pts = [(0.37 * i / np.sqrt(2), 0.37 * i / np.sqrt(2)) for i in k]
    text = ["G21 G90 G94", "G0 X0 Y0 Z0 I0 J0 K1", "G1 F3000"] + [f"X{x:.4f} Y{y:.4f}" for x, y in pts[1:]]
    text += ["X0 Y14", "M30"]
    program = parse_program(write_program(tmp_path, "\n".join(text) + "\n"), machine)
    merged = merge_collinear(program, 0.005, 0.01)
    assert merged.move_count == 2
    offset = _distance_to_segment(program.tip[1:-2], program.tip[0], program.tip[-2]).max()
    assert 0 < offset <= 1e-4
    assert merged.position_tolerance[0] == pytest.approx(0.005 - offset, abs=1e-15)
    assert np.isnan(merged.position_tolerance[1])  # the move after it: the command line's
    options = PlanOptions.for_machine(machine, position_tolerance=0.005, orientation_tolerance=0.01)
    result = plan_program(program, machine, options)
    assert result.plan.pulse.size == 2
    assert_within_bounds(result.trajectory, program, machine, options)


@pytest.mark.parametrize("change, kept", [
    ("X10\nX5", "a reversal"),
    ("X5\nX10 F1200", "a feed change"),
    ("X5 G9\nX10", "an exact stop (G9)"),
    ("X5\nG64 P0.1\nX10", "a tolerance change"),
    ("X5\nG4 P0.5\nX10", "a dwell"),
    ("X5 Y0.002\nX10 Y0", "a waypoint 0.002 mm off the line"),
    ("X5 I0.01 J0 K1\nX10 I0.02 J0 K1", "a turning tool axis"),
    ("G93\nX5 F60\nX10 F60", "inverse time"),
])
def test_what_keeps_a_waypoint(tmp_path, change, kept):
    """A line from X0 to X10 in two moves keeps its middle waypoint where (id) says why."""
    machine = load_machine("head-bc")
    text = f"G21 G90 G94\nG0 X0 Y0 Z0 I0 J0 K1\nG1 F3000\n{change}\nM30\n"
    program = parse_program(write_program(tmp_path, text), machine)
    merged = merge_collinear(program, 0.3, 0.03)
    assert merged.move_count == program.move_count, kept
    assert MERGED not in merged.counts


def test_within_the_allowance_a_waypoint_goes(tmp_path):
    """The same line with its middle waypoint 0.0004 mm off it (under MERGE_MOST_MM) merges at
    0.3 mm, not at 0.03 mm (over 1 % of it); one off by more than MERGE_MOST_MM stays at 0.3 mm."""
    machine = load_machine("head-bc")
    text = lambda off: f"G21 G90 G94\nG0 X0 Y0 Z0 I0 J0 K1\nG1 F3000\nX5 Y{off:.4f}\nX10 Y0\nM30\n"  # noqa: E731
    near = parse_program(write_program(tmp_path, text(0.0004), "near.nc"), machine)
    assert merge_collinear(near, 0.3, 0.03).move_count == 1
    assert merge_collinear(near, 0.03, 0.03).move_count == 2  # 1 % of 0.03 mm is 0.0003 mm
    far = parse_program(write_program(tmp_path, text(MERGE_MOST_MM + 0.0002), "far.nc"), machine)
    assert merge_collinear(far, 0.3, 0.03).move_count == 2


def test_the_summary_counts_merged_waypoints_and_split_moves(tmp_path):
    """The interpolate summary says how many waypoints were merged and how many long moves
    were cut to fit a window (both are the planner's, not the parser's, counts)."""
    path = write_program(tmp_path, "G21 G90 G94\nG0 X-50 Y0 Z0\nG1 X0 F60\nX50\nG1 X51 Y1 F600\nM30\n")
    interp = interpolate(path, "trunnion-ac", window_samples=10000)
    lines = "\n".join(interp.summary_lines())
    assert f"read      1 {MERGED.replace('waypoints', 'waypoint', 1)}" in lines  # one, singular
    assert "read      1 long move split into pieces that fit a window" in lines
    assert interp.result.plan.pulse.size == int(np.ceil((100.0 + 0.16) / 10.0)) + 1


def test_keep_collinear_on_the_command_line(tmp_path):
    """--keep-collinear plans every waypoint as a corner (the summary's move count); the default merges."""
    from click.testing import CliRunner

    from fircnc.cli import main

    path = write_program(tmp_path, _zigzag(1.0))
    moves = parse_program(path, load_machine("trunnion-ac")).move_count
    for flag, planned in (("--keep-collinear", moves), ("--merge-collinear", 7)):
        result = CliRunner().invoke(main, ["interpolate", str(path), flag, "-o", str(tmp_path / "z.csv")])
        assert result.exit_code == 0, result.output
        assert f"part.nc: {planned} moves" in result.output, result.output
        assert (MERGED in result.output) == (flag == "--merge-collinear")


def test_a_reversal_back_onto_its_start_merges_quietly(tmp_path):
    # X0 -> X1 -> X0: the waypoint between two coinciding neighbours has a chord of zero length;
    # its offset was computed anyway and numpy printed "invalid value encountered in divide"
    # on the user's terminal. The collinear run after the reversal still merges.
    import warnings

    machine = load_machine("trunnion-ac")
    path = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 F1200\nX1\nX0\nX-1\nX-2\nM30\n")
    program = parse_program(path, machine)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        merged = merge_collinear(program, 0.3, 0.03)
    assert merged.tip[:, 0].tolist() == [0.0, 1.0, -2.0] and merged.counts[MERGED] == 2
