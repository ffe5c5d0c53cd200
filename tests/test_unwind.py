"""A program of tool vectors that winds a limited rotary axis past its range is unwound at its
rapids: a turn in place where the tool axis is clear of the singularity, the cuts as programmed."""

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import assert_within_bounds, brute_force_axis_deviation, brute_force_tip_deviation, write_program
from fircnc.cli import main
from fircnc.engine import plan_program, prepare_pieces, prepare_program, stream_plan
from fircnc.gcode import iter_program, parse_program
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions
from fircnc.unwind import UNWOUND

RETRACT_Z = 10.0


def _passes(count: int = 3, tilt_deg: float = 30.0, retract_axis: str = "") -> str:
    """``count`` full circles of 72 moves (radius 20 mm, 1 mm deeper each), the tool tilted
    ``tilt_deg`` outwards, so the azimuth and head-bc's C turn 360 deg a pass; a retract to
    Z10 between passes (with ``retract_axis`` words on it), then a plunge at the feed."""
    tilt = np.radians(tilt_deg)
    lines = ["G21 G90 G94", f"G0 X20 Y0 Z{RETRACT_Z} I{np.sin(tilt):.6f} J0 K{np.cos(tilt):.6f}"]
    for p in range(count):
        lines.append(f"G1 Z{-p:.3f} F1200")
        for k in range(1, 73):
            phi = np.radians(5 * k)
            lines.append(f"G1 X{20 * np.cos(phi):.4f} Y{20 * np.sin(phi):.4f} Z{-p:.3f} "
                         f"I{np.sin(tilt) * np.cos(phi):.6f} J{np.sin(tilt) * np.sin(phi):.6f} K{np.cos(tilt):.6f}")
        lines.append(f"G0 Z{RETRACT_Z} {retract_axis}".strip())
    return "\n".join(lines + ["M30"]) + "\n"


@pytest.fixture(scope="module")
def head_bc():
    return load_machine("head-bc")


def test_three_turns_on_a_c_of_two_unwind_at_the_retracts(tmp_path, head_bc):
    """Three passes wind C 1080 deg, its range 720 (a range error before): C starts at -360 and
    turns back a whole turn once, in place at the top of the last retract. The cuts keep to the
    program as written (the tip everywhere, the tool axis below the retract plane), C stays in
    range."""
    program = parse_program(write_program(tmp_path, _passes()), head_bc)
    prepared = prepare_program(program, head_bc, PlanOptions.for_machine(head_bc))
    assert prepared.counts[UNWOUND] == 1  # the fewest: three turns on a range of two
    turns = np.flatnonzero(np.all(np.isclose(np.diff(prepared.tip, axis=0), 0.0), axis=1))
    assert len(turns) > 2 and np.allclose(prepared.tip[turns + 1, 2], RETRACT_Z)  # in place, at the top
    assert (prepared.move_lines[turns] == 3 + 74 + 73).all()  # on the second retract's line
    options = PlanOptions.for_machine(head_bc)
    result = plan_program(program, head_bc, options)
    traj = result.trajectory
    c = np.degrees(traj.joints[:, head_bc.index("C")])
    assert c.min() >= -360.0 - 1e-6 and c.max() <= 360.0 + 1e-6
    assert c.max() - c.min() > 300.0  # the passes do turn C round
    assert_within_bounds(traj, prepared, head_bc, options)  # against the path as planned, turns included
    assert brute_force_tip_deviation(traj.tip, program.tip).max() <= options.position_tolerance + 1e-9
    cutting = traj.tip[:, 2] < RETRACT_Z - 1.0
    axis_error = brute_force_axis_deviation(traj.tip[cutting], traj.axis[cutting], program.tip, program.axis,
                                            2.0 * options.position_tolerance)
    assert axis_error.max() <= options.orientation_tolerance + 1e-6


def test_the_unwinds_carry_over_from_piece_to_piece(tmp_path, head_bc):
    """Read in pieces of 40 moves, each piece continues from the joints where the last one left
    the axis, and a piece is unwound only up to its last run of rapids, whose turn the next piece
    decides with the block after it: the streamed motion keeps C in range and the tip on the
    program. (The first piece alone cannot see that starting C at -360 would save a turn, so
    this takes two turns where the whole program read at once takes one.)"""
    path = write_program(tmp_path, _passes())
    options = PlanOptions.for_machine(head_bc)
    pieces = list(prepare_pieces(iter_program(path, head_bc, piece_moves=40), head_bc, options))
    assert len(pieces) > 4
    assert sum(p.counts.get(UNWOUND, 0) for p in pieces) == 2
    blocks = list(stream_plan(iter(pieces), head_bc, options))
    joints = np.concatenate([b.joints for b in blocks])
    tip = np.concatenate([b.tip for b in blocks])
    c = np.degrees(joints[:, head_bc.index("C")])
    assert c.min() >= -360.0 - 1e-6 and c.max() <= 360.0 + 1e-6
    assert brute_force_tip_deviation(tip, parse_program(path, head_bc).tip).max() <= options.position_tolerance + 1e-9
    step = np.abs(np.diff(joints, axis=0)) * options.servo_rate / head_bc.limit_table()[:, 0]
    assert step.max() <= 1.0 + 1e-6  # no jump anywhere, seams and turns included


@pytest.mark.parametrize("retract_axis", ["", "I0 J0 K1"])
def test_report_measures_a_log_against_the_unwound_program(tmp_path, head_bc, retract_axis):
    """``fircnc report --log`` measures the CSV against the program with the planner's unwinds:
    the turn in place is part of the path (tilted off the pole where the retract is on it), so
    the log is within bounds (exit 0)."""
    path = write_program(tmp_path, _passes(retract_axis=retract_axis))
    runner = CliRunner()
    out = tmp_path / "wind.csv"
    result = runner.invoke(main, ["interpolate", str(path), "-m", "head-bc", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert f"read      1 {UNWOUND.replace('unwinds', 'unwind', 1)}" in result.output
    report = runner.invoke(main, ["report", str(path), "-m", "head-bc", "--log", str(out)])
    assert report.exit_code == 0, report.output


def test_a_retract_on_the_singularity_unwinds_tilted_off_it(tmp_path, head_bc):
    """With the tool vertical on the retracts (head-bc's pole), turning C there would not move
    the tool axis, which the planner follows (a range error before): the turn tilts B off the
    pole by UNWIND_CLEARANCE at the top of the retract, turns C there and tilts back, the tip
    held. Once, as with tilted retracts; C stays in range; every sample within bounds of the
    program as unwound, the tip within the tolerance of the program as written and the tool
    axis too while cutting."""
    from fircnc.kinematics import singular_distance
    from fircnc.unwind import UNWIND_CLEARANCE

    program = parse_program(write_program(tmp_path, _passes(retract_axis="I0 J0 K1")), head_bc)
    options = PlanOptions.for_machine(head_bc)
    prepared = prepare_program(program, head_bc, options)
    assert prepared.counts[UNWOUND] == 1
    held = np.flatnonzero(np.all(np.isclose(np.diff(prepared.tip, axis=0), 0.0), axis=1))
    turn = held[prepared.move_lines[held] == 3 + 74 + 73]  # on the second retract's line, at its top
    assert len(turn) > 2 and np.allclose(prepared.tip[turn + 1, 2], RETRACT_Z)
    off_pole = singular_distance(head_bc, prepared.axis[turn + 1])
    assert off_pole.max() == pytest.approx(UNWIND_CLEARANCE, rel=1e-9)  # tilted, as far as that
    np.testing.assert_allclose(prepared.axis[turn[-1] + 1], [0.0, 0.0, 1.0], atol=1e-12)  # and back, vertical
    result = plan_program(program, head_bc, options)
    traj = result.trajectory
    c = np.degrees(traj.joints[:, head_bc.index("C")])
    assert c.min() >= -360.0 - 1e-6 and c.max() <= 360.0 + 1e-6 and c.max() - c.min() > 300.0
    assert_within_bounds(traj, prepared, head_bc, options)
    assert brute_force_tip_deviation(traj.tip, program.tip).max() <= options.position_tolerance + 1e-9
    cutting = traj.tip[:, 2] < RETRACT_Z - 1.0
    axis_error = brute_force_axis_deviation(traj.tip[cutting], traj.axis[cutting], program.tip, program.axis,
                                            2.0 * options.position_tolerance)
    assert axis_error.max() <= options.orientation_tolerance + 1e-6
