"""G-code dialect and bad input: every case exits 2 with one line FILE:LINE: message and no output."""

import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from click.testing import CliRunner

from conftest import write_program
from fircnc.cli import main
from fircnc.errors import FircncError
from fircnc.kinematics import forward_kinematics
from fircnc.gcode import parse_program
from fircnc.gcode_words import _tokenize_general, tokenize
from fircnc.machine import load_machine

GOOD_START = "G21 G90 G94\nG1 X0 Y0 Z0 I0 J0 K1 F1200\n"

BAD_PROGRAMS = [
    # (name, program text, line, message fragment)
    ("unknown word", GOOD_START + "X10 U5\n", 3, "U5: unknown word U"),
    ("unknown G code", GOOD_START + "G12 X10\n", 3, "G12: unknown or unsupported G code"),
    ("bad number", GOOD_START + "X1.2.3\n", 3, "'X1.2.3': X needs a number"),
    ("letter without number", GOOD_START + "X10 F\n", 3, "'F': F needs a number"),
    ("no feed", "G21 G90\nG1 X0 Y0 Z0\nX10\n", 2, "no feed"),
    ("zero feed", GOOD_START + "X10 F0\n", 3, "F0: the feed must be positive"),
    ("zero tool vector", GOOD_START + "X10 I0 J0 K0\n", 3, "the tool vector is zero"),
    ("unreachable tool vector", GOOD_START + "X10 I0 J0 K-1\n", 3, "outside the reach"),
    ("rotary angle out of range", GOOD_START + "X10 A-45\n", 3, "A-45: A is outside its range -30..120 deg"),
    ("rotary axis the machine lacks", GOOD_START + "X10 B10\n", 3, "the machine has no rotary axis B"),
    ("no motion", "G21 G90\nG1 X0 Y0 Z0 F100\n", 2, "no motion"),
    ("one point", "G21 G90\nG0 X10\n", 2, "its first programmed point is where the motion starts"),
    ("arc end off the arc", GOOD_START + "G3 X10 Y10 I5 J6\n", 3, "G3: the end point is not on the arc"),
    ("arc radius too small", GOOD_START + "G2 X10 Y10 R5\n", 3, "R5: radius 5 mm is too small"),
    ("R full circle", GOOD_START + "G2 X0 Y0 R5\n", 3, "an R arc cannot be a full circle"),
    ("arc centre off the plane", GOOD_START + "G2 X10 Y0 I5 K1\n", 3, "K1: G2 in G17 takes I and J"),
    ("arc with rotary angles", GOOD_START + "G2 X10 Y0 I5 A10\n", 3, "an arc keeps the tool axis"),
    ("arc without a centre", GOOD_START + "G2 X10 Y0\n", 3, "G2 needs the centre (I J) or the radius (R)"),
    ("R without an arc", GOOD_START + "G1 X10 R5\n", 3, "R5: R (arc radius) belongs with G2/G3"),
    ("centre and radius", GOOD_START + "G3 X10 Y0 I5 R5\n", 3, "not both"),
    ("subroutine", GOOD_START + "O100 SUB\n", 3, "O-word subroutines are not supported"),
    ("program number with words", GOOD_START + "O100 X5\n", 3, "O-word subroutines are not supported"),
    ("G28 and G4", GOOD_START + "G28 G4 P1\n", 3, "same modal group"),
    ("unknown keyword", GOOD_START + "TRAFOON\n", 3, "'TRAFOON': unknown word"),
    ("E without G187", GOOD_START + "X10 E5\n", 3, "E5: E belongs with G187"),
    ("subprogram call", GOOD_START + "M98 P1000\n", 3, "M98: subprogram calls (M97/M98/M198) are not followed"),
    ("local subprogram call", GOOD_START + "X5\nM97 P20\n", 4, "M97: subprogram calls"),
    ("cycle without R", GOOD_START + "G81 X5 Y5 Z-3\n", 3, "G81: G81 needs R"),
    ("peck without Q", GOOD_START + "G83 X5 Y5 Z-3 R2\n", 3, "G83 needs Q"),
    ("cycle in G91", GOOD_START + "G91 G81 X5 Y5 Z-3 R2\n", 3, "canned cycles in G91 are not read"),
    ("cycle in G18", GOOD_START + "G18 G81 X5 Y5 Z-3 R2\n", 3, "canned cycles are read in G17 (XY) only"),
    ("tapping", GOOD_START + "G84 X5 Y5 Z-3 R2\n", 3, "G84 (a tapping or boring cycle tied to the spindle)"),
    ("hole bottom above R", GOOD_START + "G81 X5 Y5 Z3 R2\n", 3, "the hole's bottom Z3 lies above its R2"),
    ("zero peck", GOOD_START + "G83 X5 Y5 Z-3 R2 Q0\n", 3, "Q0: the peck Q must be positive"),
    ("rotation without R", GOOD_START + "G68 X0 Y0\n", 3, "G68 needs its angle R"),
    ("rotation off its plane", GOOD_START + "G68 X0 Z1 R30\n", 3, "Z1: G68 in G17 takes X Y (centre)"),
    ("swivel by solid angles", GOOD_START + 'CYCLE800(1,"TC1",200000,64,0,0,0,0,30,0,0,0,0,1,100,1)\n', 3,
     "only axis-by-axis swivelling (_MODE 0-63)"),
    ("swivel with a word", GOOD_START + 'G0 CYCLE800(1,"TC1",200000,57,0,0,0,0,30,0,0,0,0,1,100,1)\n', 3,
     "a CYCLE800 block takes nothing else"),
    ("tilted plane twice", GOOD_START + "G68.2 X0 Y0 Z0 I0 J45 K0\nG68.2 J10\n", 4, "already active: cancel it with G69"),
    ("tilted plane by other means", GOOD_START + "G68.2 P1 X0 Y0 Z0 I0 J45 K0\n", 3, "only Euler angles (G68.2 P0)"),
    ("G53.1 without a plane", GOOD_START + "G53.1\n", 3, "give one with G68.2 first"),
    ("tool vector in a tilted plane", GOOD_START + "G68.2 J20\nG1 X5 I0 J0 K1\n", 4, "tool vectors in a tilted"),
    ("parameter", GOOD_START + "#1=5\n", 3, "parameters (#) are not supported"),
    ("G92", GOOD_START + "G92 X0\n", 3, "G92"),
    ("same modal group", GOOD_START + "G0 G1 X10\n", 3, "same modal group"),
    ("inverse time without F", "G21 G93\nG1 X0 Y0 Z0 F60\nX10\n", 3, "G93 inverse time needs F"),
    ("unclosed comment", GOOD_START + "X10 (oops\n", 3, "not closed"),
    ("joint leaves its range", "G21 G90\nG1 X0 Y0 Z0 F1200\nX390\nX420\n", 4, "joint X leaves its range"),
    ("word twice", GOOD_START + "X10 X20\n", 3, "X20: X appears twice"),
    ("Heidenhain conversational", "0 BEGIN PGM PART MM\n1 L X+10 Y+5 R0 FMAX\n", 1,
     "Heidenhain conversational (Klartext) is not read"),
    ("LinuxCNC cubic spline", GOOD_START + "G5 X10 Y5 I1 J1 P1 Q1\n", 3, "LinuxCNC splines (G5, G5.1)"),
    ("LinuxCNC quadratic spline", GOOD_START + "G5.1 X10 Y5 I1 J1\n", 3, "takes no coordinates"),
    ("LinuxCNC lathe radius mode", GOOD_START + "G8\n", 3, "needs its P or Q"),
]


@pytest.mark.parametrize("name,text,line,fragment", BAD_PROGRAMS, ids=[c[0] for c in BAD_PROGRAMS])
def test_bad_program(tmp_path, name, text, line, fragment):
    program = write_program(tmp_path, text)
    out = tmp_path / "out.csv"
    out.write_text("keep me")  # an existing output must survive a failed run untouched
    result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(out)])
    assert result.exit_code == 2, result.output
    message = result.output.strip()
    assert "\n" not in message and "Traceback" not in message
    assert message.startswith(f"{program}:{line}: "), message
    assert fragment in message
    assert out.read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv", "part.nc"]  # no temporary left


def test_missing_and_non_text_files(tmp_path):
    runner = CliRunner()
    missing = tmp_path / "nope.nc"
    result = runner.invoke(main, ["interpolate", str(missing)])
    assert result.exit_code == 2 and result.output.strip() == f"{missing}: no such file"
    binary = tmp_path / "blob.nc"
    binary.write_bytes(b"G0 X0\n\x00\x01\x02")
    result = runner.invoke(main, ["interpolate", str(binary)])
    assert result.exit_code == 2 and result.output.strip() == f"{binary}:2: not a text file (NUL byte)"
    assert not (tmp_path / "blob.csv").exists()


@pytest.fixture(scope="module")
def ac():
    return load_machine("trunnion-ac")


def test_dialect_spacing_case_comments_and_line_ends(tmp_path, ac):
    text = ("%\r\n(header comment)\r\nn10 g21g90g94\r\n/ G1 X99 (block delete)\r\n"
            "N20 G1X1.5Y-2.Z.5 F600 ; trailing comment\r\n   \r\nN30 x3 (mid) y0 m8\r\nM30\r\nG1 X50\r\n%\r\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.tip, [[1.5, -2.0, 0.5], [3.0, 0.0, 0.5]])
    assert prog.lines.tolist() == [5, 7]
    np.testing.assert_allclose(prog.feed, [10.0])  # F600 mm/min = 10 mm/s
    assert prog.counts["block-delete lines skipped"] == 1
    assert prog.counts["M codes ignored"] == 1


def test_tool_vector_rules_and_siemens_aliases(tmp_path, ac):
    text = GOOD_START + "X1 I3 K4\nX2\nX3 A3=0 B3=1 C3=0\n"
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.axis[1], [0.6, 0, 0.8])  # missing J is 0, normalised
    np.testing.assert_allclose(prog.axis[2], [0.6, 0, 0.8])  # no I J K: kept
    np.testing.assert_allclose(prog.axis[3], [0, 1, 0])


def test_rotary_words_are_joint_positions(tmp_path, ac):
    prog = parse_program(write_program(tmp_path, GOOD_START + "X1 A30 C90\n"), ac)
    a, c = np.radians(30), np.radians(90)
    np.testing.assert_allclose(prog.axis[1], [np.sin(a) * np.sin(c), np.sin(a) * np.cos(c), np.cos(a)], atol=1e-15)


def test_incremental_inch_and_zero_length_moves(tmp_path, ac):
    text = "G20 G91 G94\nG1 X0 Y0 Z0 F10\nX1\nX0\nG21 X1\n"
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.tip[:, 0], [0, 25.4, 26.4])
    np.testing.assert_allclose(prog.feed, [10 * 25.4 / 60, 10 * 25.4 / 60])
    assert prog.counts["zero-length moves dropped"] == 1


def test_inverse_time_and_blend_modes(tmp_path, ac):
    text = ("G21 G90 G94\nG1 X0 Y0 Z0 F600\nG93 X10 F30\nX20 F60\nG94 G64 P0.05 Q0.01 X30 F600\n"
            "G61 X40\nG64 X50\nG4 P0.25\nX60\nM0\nX70\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.duration[:2], [2.0, 1.0])
    assert np.isnan(prog.feed[0]) and prog.feed[2] == 10.0
    np.testing.assert_allclose(prog.position_tolerance[2], 0.05)
    np.testing.assert_allclose(prog.orientation_tolerance[2], 0.01)
    assert prog.exact_stop.tolist() == [False, False, False, True, True, True, False]
    assert prog.dwell.tolist() == [0, 0, 0, 0, 0.25, 0, 0]
    assert np.isnan(prog.position_tolerance[4])  # G64 without P: back to the command line


def test_fanuc_dwell_in_x_and_a_dwell_before_the_motion(tmp_path, ac):
    """Fanuc and Haas write the dwell as G04 X (s): read as P, unscaled by G20 (a time, not a
    length); with other coordinates it is a move and refused as one. A dwell before the first
    move is counted as ignored (the trajectory starts at rest with the motion), not lost quietly."""
    text = "G20\nG1 X0 Y0 Z0 F60\nG04 X1.5\nX1\nG4 X0.5\nX2\n"
    prog = parse_program(write_program(tmp_path, text), ac)
    assert prog.dwell.tolist() == [0.5, 0.0] and prog.exact_stop.tolist() == [True, False]
    assert prog.counts["dwells before the first move ignored (the trajectory starts with the motion)"] == 1
    assert prog.counts["dwells (G4)"] == 1
    with pytest.raises(FircncError, match=r":3: G4: a dwell needs P"):
        parse_program(write_program(tmp_path, "G1 X0 Y0 Z0 F60\nX1\nG4 X1.5 Y2\n"), ac)


def test_siemens_dwells_in_seconds_and_in_spindle_revolutions(tmp_path, ac):
    """Siemens writes the dwell as G4 F (s): read as P, and the modal feed stays the one before
    (F is the time in that block, not a feed); G4 S is that many spindle revolutions at the S
    programmed before (refused naming the word where none was). With P given, F is the feed as
    in RS274NGC."""
    text = "G71 G90 G94\nG1 X0 Y0 Z0 F600\nX1\nG4 F2.5\nX2\nG4 P0.5 F1200\nX3\n"
    prog = parse_program(write_program(tmp_path, text), ac)
    assert prog.dwell.tolist() == [2.5, 0.5, 0.0] and prog.exact_stop.tolist() == [True, True, False]
    np.testing.assert_allclose(prog.feed, [10.0, 10.0, 20.0])  # mm/s: F600 kept after G4 F2.5, then F1200
    assert prog.counts["dwells given as G4 F (Siemens: F is the time in s there; the feed stays)"] == 1
    # G4 S: that many spindle revolutions at the S before it (S8000: 100 turns in 0.75 s); it
    # leaves the spindle speed as it was (a second G4 S30 is 30 turns at S8000 too)
    turns = parse_program(write_program(tmp_path, "G71 G90 G94\nS8000 M3\nG1 X0 Y0 Z0 F600\nX1\nG4 S100\nX2\n"
                                                  "G4 S30\nX3\n"), ac)
    np.testing.assert_allclose(turns.dwell, [100 * 60 / 8000, 30 * 60 / 8000, 0.0])
    assert turns.counts["dwells given as G4 S (Siemens: spindle revolutions at the S programmed before)"] == 2
    with pytest.raises(FircncError, match=r":4: S100: G4 S \(Siemens: a dwell in spindle revolutions\) needs "
                                          r"the spindle speed"):
        parse_program(write_program(tmp_path, "G71 G90 G94\nG1 X0 Y0 Z0 F600\nX1\nG4 S100\nX2\n"), ac)


def test_stops_and_the_program_end_act_after_their_blocks_motion(tmp_path, ac):
    """RS274NGC executes M0/M1/M2/M30 last in a block: `G1 Y10 M30` moved nowhere (the end came
    first and dropped the move), `G1 Y10 M0` stopped before Y10 instead of at it. Blocks after
    the end are counted as ignored."""
    ended = parse_program(write_program(tmp_path, "G0 X0 Y0 Z0\nG1 X10 F100\nG1 Y10 M30\nG1 X50\n(c)\nX60\n"), ac)
    np.testing.assert_allclose(ended.tip[-1], [10, 10, 0])
    assert ended.move_count == 2 and ended.counts["blocks after the program end (M2/M30) ignored"] == 2
    stopped = parse_program(write_program(tmp_path, "G0 X0 Y0 Z0\nG1 X10 F100\nG1 Y10 M0\nX0\n"), ac)
    assert stopped.exact_stop.tolist() == [False, True, False]
    looped = parse_program(write_program(tmp_path, "G0 X0 Y0 Z0\nG1 X10 F100\nG1 Y10 M99\nX50\n"), ac)
    np.testing.assert_allclose(looped.tip[-1], [10, 10, 0])  # M99 ends this run (after its block's move)
    assert looped.counts["M99 taken as the program end (a main program's M99 runs it again)"] == 1
    alone = parse_program(write_program(tmp_path, "G0 X0 Y0 Z0\nG1 X10 F100\nM1\nG1 Y10\nX0\n"), ac)
    assert alone.exact_stop.tolist() == [True, False, False]
    assert "M codes ignored" not in stopped.counts


def test_siemens_addresses_with_equals_and_per_word_modes(tmp_path, ac):
    """Siemens posts write X=10, A=-5 and X=IC(5) / Y=AC(2) / C=DC(45): the word's own
    incremental or absolute mode over G90/G91 (the parenthesis there is no comment); ACP/ACN (a
    direction of turn), expressions, and IC() on a feed are refused by name."""
    text = ("G1 X0 Y0 Z0 A0 C0 F600\nG1 X=IC(5) Y=AC(2) Z=1.5 (a comment) A=10\n"
            "G91 X=AC(0) Y=1 C=DC(45)\nG90 X=IC(-1) A=IC(5)\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    ends = [int(np.flatnonzero(prog.lines == line)[-1]) for line in (1, 2, 3, 4)]  # (C turns in chords)
    np.testing.assert_allclose(prog.tip[ends], [[0, 0, 0], [5, 2, 1.5], [0, 3, 1.5], [-1, 3, 1.5]], atol=1e-12)
    a, c = math.radians(15), math.radians(45)  # A 0 -> 10 -> 10 -> 15, C 0 -> 0 -> 45 -> 45
    last = forward_kinematics(ac, np.array([[0, 0, 0, a, c]]))[1][0]
    np.testing.assert_allclose(prog.axis[-1], last, atol=1e-12)
    for bad, words in (("G1 C=ACP(10)", "ACP (a direction of turn) is not supported"),
                       ("G1 X=R1", "'X=R1': X needs a number (expressions"),
                       ("G1 X1 F=IC(10)", "IC() belongs with the axes"), ("G1 X=", "'X=': X needs a number")):
        with pytest.raises(FircncError, match=re.escape(words)):
            parse_program(write_program(tmp_path, f"G1 X0 Y0 Z0 F600\n{bad}\n"), ac)


def test_canned_cycles_expand_as_rs274ngc_does(tmp_path, ac):
    """G81/G82/G83/G73/G85/G89 become the moves RS274NGC gives them: rapid over at the current
    level (or R where that is below), rapid down to R, the feeds down (G83: back to R and down
    again to 0.254 mm above the last peck; G73: back off 0.254 mm), an exact stop at every bottom
    (G82/G89 dwell P s there), out at rapid to the first level (G98) or R (G99); G85/G89 feed out
    to R. The expected waypoints are written out by hand."""
    text = ("G90 G17 G94\nG0 X0 Y0 Z20 I0 J0 K1\nG98 G81 X10 Y0 Z-5 R2 F300\nG99 G83 X20 Z-9 Q4\n"
            "G82 X30 P0.5\nG73 X40 Z-7 Q3\nG89 X50 Z-4 P0.25\nG80\nG0 Z30\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    c = 0.254
    expected = [  # (x, z, rapid into it, exact stop at it, dwell there)
        (0, 20, None, False, 0), (10, 20, True, False, 0), (10, 2, True, False, 0), (10, -5, False, True, 0),
        (10, 20, True, False, 0),  # G98: back to the first level
        (20, 20, True, False, 0), (20, 2, True, False, 0), (20, -2, False, True, 0), (20, 2, True, False, 0),
        (20, -2 + c, True, False, 0), (20, -6, False, True, 0), (20, 2, True, False, 0),
        (20, -6 + c, True, False, 0), (20, -9, False, True, 0), (20, 2, True, False, 0),  # G99: to R
        (30, 2, True, False, 0), (30, -9, False, True, 0.5), (30, 2, True, False, 0),
        (40, 2, True, False, 0), (40, -1, False, True, 0), (40, -1 + c, True, False, 0), (40, -4, False, True, 0),
        (40, -4 + c, True, False, 0), (40, -7, False, True, 0), (40, 2, True, False, 0),
        (50, 2, True, False, 0), (50, -4, False, True, 0.25), (50, 2, False, False, 0),
        (50, 30, True, False, 0)]
    np.testing.assert_allclose(prog.tip[:, [0, 2]], [(x, z) for x, z, *_ in expected], atol=1e-12)
    np.testing.assert_allclose(prog.tip[:, 1], 0.0)
    assert prog.rapid.tolist() == [r for _, _, r, _, _ in expected[1:]]
    assert prog.exact_stop[:-1].tolist() == [e for _, _, _, e, _ in expected[1:-1]]
    np.testing.assert_allclose(prog.dwell, [d for *_, d in expected[1:]])
    assert prog.counts["holes by canned cycles (G83) as moves"] == 1
    from fircnc.gcode import MS_LIKE_COUNT

    assert MS_LIKE_COUNT not in prog.counts
    fanuc = parse_program(write_program(tmp_path, "G0 X0 Y0 Z20\nG82 X5 Y5 Z-2 R2 P500 F300\nG80\nG4 P1000\n"
                                                  "G4 P12.5\nG0 X0\n"), ac)
    assert fanuc.counts[MS_LIKE_COUNT] == 2  # P500 and P1000 read as s, with a warning; P12.5 has its point


def test_drilled_holes_reach_their_depth_and_stay_within_bounds(tmp_path):
    """Planned, every hole bottom is reached to the micrometre (an exact stop there, not a blend
    that turns back up to the tolerance early), in a tilted plane too; every sample within the
    tolerances and limits by the brute-force checker."""
    from conftest import assert_within_bounds
    from fircnc.pipeline import interpolate

    text = ("G90 G17 G94\nG0 X0 Y0 Z30 I0 J0 K1\nG81 X10 Y0 Z-5 R2 F600\nX20 Y5\nG83 X30 Y0 Z-8 Q3\nG80\n"
            "G68.2 X0 Y0 Z0 I0 J20 K0\nG53.1\nG0 X0 Y0 Z30\nG81 X10 Y10 Z-3 R2 F600\nG80\nG69\nG0 Z40\n")
    interp = interpolate(write_program(tmp_path, text), "trunnion-ac")
    assert_within_bounds(interp.trajectory, interp.program, interp.machine, interp.options)
    tip = interp.trajectory.tip
    for hole, depth in (([10, 0], -5), ([20, 5], -5), ([30, 0], -8)):
        near = np.linalg.norm(tip[:, :2] - hole, axis=1) < 1e-6
        assert abs(tip[near, 2].min() - depth) < 1e-6
    rotation = _rotation(0, 20)
    bottom = rotation @ np.array([10, 10, -3])
    assert np.linalg.norm(tip - bottom, axis=1).min() < 1e-6


def test_spindle_modes_second_home_and_extended_work_offsets(tmp_path, ac):
    """G96/G97 (spindle speed modes) and Fanuc G54.1 P / Haas G154 P (more work offsets) leave the
    tool path alone and are counted; G30 (second home) stops the path there, as G28 does."""
    text = "G97 S8000 M3\nG54.1 P3\nG0 X0 Y0 Z0\nG1 X10 F600\nG154 P20\nG30 G91 Z0\nG90\nG1 Y10\nG96 S200\nX0\n"
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.tip, [[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]])
    assert prog.exact_stop.tolist() == [True, False, False]
    assert prog.counts["spindle speed modes (G96/G97) ignored"] == 2
    assert prog.counts["extended work offsets (G54.1/G154 P) ignored"] == 2
    assert prog.counts["home returns (G28/G30) ignored: stopped there"] == 1


def test_siemens_cycle800_axis_by_axis_swivel(tmp_path):
    """Siemens CYCLE800 (_MODE 57: A about X, then B about the new Y, then C about the new Z):
    the frame moved to X0 Y0 Z0, turned, moved by X1 Y1 Z1 in it; the tool turned onto its Z
    in place; CYCLE800() deselects. The points by Rodrigues rotations built apart."""
    head = load_machine("head-bc")
    text = ('G0 X0 Y0 Z50 A3=0 B3=0 C3=1\nCYCLE800(4,"TC1",200000,57,10,0,0,20,-30,15,1,2,5,1,100,1)\n'
            "G0 X0 Y0 Z10\nG1 Z0 F300\nG1 X20 F1200\nCYCLE800()\nG0 Z80\nM30\n")
    prog = parse_program(write_program(tmp_path, text), head)
    rotation = _rotation(0, 20) @ _rotation(1, -30) @ _rotation(2, 15)
    origin = np.array([10.0, 0, 0]) + rotation @ np.array([1.0, 2, 5])
    for index, in_plane in ((2, [0, 0, 10]), (3, [0, 0, 0]), (4, [20, 0, 0])):
        np.testing.assert_allclose(prog.tip[index], origin + rotation @ in_plane, atol=1e-9)
    np.testing.assert_allclose(prog.tip[1], [0, 0, 50], atol=1e-12)
    np.testing.assert_allclose(prog.axis[1], rotation[:, 2], atol=1e-12)
    np.testing.assert_allclose(prog.tip[5], [*prog.tip[4][:2], 80], atol=1e-9)  # deselected
    assert prog.counts["swivel planes (CYCLE800), the tool turned onto each"] == 1
    assert prog.counts["swivel planes deselected (CYCLE800)"] == 1


def test_coordinate_rotation_g68(tmp_path, ac):
    """Fanuc G68 X Y R turns the coordinates by R deg about X Y in G17 (about Y in G18, positive
    from Z to X), until G69: the expected points by hand."""
    text = "G0 X0 Y0 Z0\nG68 X10 Y0 R90\nG1 X20 Y0 F600\nX20 Y10\nG69\nG1 X0 Y0\nG18 G68 X0 Z0 R30\nX10 Z0\nG69\n"
    prog = parse_program(write_program(tmp_path, text), ac)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    np.testing.assert_allclose(prog.tip, [[0, 0, 0], [10, 10, 0], [0, 10, 0], [0, 0, 0], [10 * c, 0, -10 * s]],
                               atol=1e-12)
    assert prog.counts["coordinate rotations (G68)"] == 2
    assert prog.counts["G69 cancels of a rotation or tilted plane"] == 2


def _rotation(axis: int, degrees: float) -> np.ndarray:
    """Rodrigues' rotation about a coordinate axis: an expectation built apart from euler_zxz."""
    k = np.zeros(3)
    k[axis] = 1.0
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    t = math.radians(degrees)
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def test_tilted_working_plane_g68_2_and_g53_1(tmp_path, ac):
    """Fanuc/Haas 3+2 programs: G68.2 X Y Z I J K puts the working plane's origin at X Y Z and
    turns it by the Euler angles (about Z by I, the new X by J, the new Z by K); coordinates,
    G91 steps and G2/G3 arcs are then the plane's; G53.1 turns the tool onto its Z at rapid in
    place; G69 goes back to the workpiece frame. Checked against the rotation built from
    Rodrigues' formula in the intrinsic order."""
    i, j, k = 25.0, 35.0, -40.0
    rotation = _rotation(2, i) @ _rotation(0, j) @ _rotation(2, k)
    origin = np.array([10.0, -4.0, 5.0])
    text = ("G90 G17 G69\nG0 X0 Y0 Z60 I0 J0 K1\nG68.2 X10 Y-4 Z5 I25 J35 K-40\nG53.1\nG0 X0 Y0 Z10\n"
            "G1 Z0 F300\nX20 F1200\nG91 Y10\nG90\nG3 X10 Y20 I-10 J0\nG0 Z10\nG69\nG0 Z60\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    def at(line):  # the last waypoint of a line
        return int(np.flatnonzero(prog.lines == line)[-1])
    expected = {5: [0, 0, 10], 6: [0, 0, 0], 7: [20, 0, 0], 8: [20, 10, 0], 10: [10, 20, 0], 11: [10, 20, 10]}
    for line, in_plane in expected.items():
        np.testing.assert_allclose(prog.tip[at(line)], origin + rotation @ in_plane, atol=1e-9)
    np.testing.assert_allclose(prog.tip[at(4)], [0, 0, 60], atol=1e-12)  # G53.1 turns the tool in place
    np.testing.assert_allclose(prog.axis[at(4)], rotation[:, 2], atol=1e-12)
    np.testing.assert_allclose(prog.axis[at(2)], [0, 0, 1], atol=1e-12)
    after = prog.tip[at(13)]  # G69: Z60 in the workpiece frame, X and Y where the plane left them
    np.testing.assert_allclose(after, [*prog.tip[at(11)][:2], 60], atol=1e-9)
    # the arc's chords lie on the circle of radius 10 about the plane point (10, 10, 0)
    arc = prog.tip[at(8) + 1:at(10) + 1]
    local = (arc - origin) @ rotation
    np.testing.assert_allclose(local[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.hypot(local[:, 0] - 10, local[:, 1] - 10), 10.0, atol=1e-9)
    assert len(arc) > 10 and prog.counts["tilted planes (G68.2)"] == 1
    assert prog.counts["turns of the tool onto a tilted plane (G53.1)"] == 1


def test_a_tilted_plane_program_plans_within_bounds(tmp_path):
    """A 3+2 pocket on a face tilted 30 deg, planned on the A/C table: every sample within the
    tolerances and joint limits by the brute-force checker."""
    from conftest import assert_within_bounds
    from fircnc.pipeline import interpolate

    text = ("G90 G17 G69\nG0 X0 Y0 Z50 A0 C0\nG68.2 X10 Y0 Z5 I0 J30 K0\nG53.1\nG0 X0 Y0 Z10\nG1 Z0 F300\n"
            "X20 F1200\nY10\nG3 X10 Y20 I-10 J0\nG1 X0\nY0\nG0 Z10\nG69\nG0 Z50\nM30\n")
    interp = interpolate(write_program(tmp_path, text), "trunnion-ac")
    assert_within_bounds(interp.trajectory, interp.program, interp.machine, interp.options)


def test_rapid_moves_are_blended_and_fast(tmp_path):
    from fircnc.pipeline import interpolate

    text = "G21 G90 G94\nG0 X0 Y0 Z0\nG0 X100 Y0 Z0\nG0 X100 Y100\n"
    r = interpolate(write_program(tmp_path, text), "trunnion-ac").result
    assert r.plan.overlap[0] > 0  # blended, not an exact stop
    assert r.plan.feed.max() > 0.9 * 30.0  # near the 30 mm/s axis limit


ARCS = GOOD_START + """G3 X10 Y10 I5 J5
G2 X20 Y0 R10
G2 X20 Y0 I5 J0
G18 G3 X30 Z-5 K-2.5 I5
G19 G2 Y10 Z0 R-8
G17 G91 G3 X-10 Y0 Z-3 I-5 J0
G90 G1 X0 Y0 Z0
"""


def test_arc_end_points_off_the_circle_are_read_as_linuxcnc_reads_them(tmp_path):
    """A centre-format arc whose end point misses the start's circle (a post's rounding) is read
    where LinuxCNC reads it (interp_arc.cc: radii at most T = 0.02 sqrt(2) mm apart in G21,
    0.002 sqrt(2) in in G20, or at most 0.1 % of the radius while at most 100 T) and cut as a
    spiral from the start's radius to the end's, ending exactly on the end point; beyond that it
    is a one-line error naming the line. A G20 arc missing by 0.0025 in (0.0635 mm, a 4-decimal
    post's rounding twice) reads; the same miss in mm does not. An R arc reads while half its
    chord exceeds R by at most LinuxCNC's 0.00005 in (0.00127 mm)."""
    from fircnc.gcode import arc_radii_differ

    machine = load_machine("trunnion-ac")
    start = "G1 X0 Y0 Z0 I0 J0 K1 F600\n"
    accepted = [("G21", "G2 X10.02 Y0 I5 J0", (5.0, 0.0), 5.0, 5.02),  # 0.02 mm <= T, 0.4 % of r
                ("G21", "G2 X200.09 Y0 I100 J0", (100.0, 0.0), 100.0, 100.09),  # 0.09 mm > T but 0.09 %
                ("G20", "G2 X0.4025 Y0 I0.2 J0", (5.08, 0.0), 5.08, 5.1435)]  # 0.0635 mm <= 0.0718 mm
    for units, arc, centre, r0, r1 in accepted:
        program = parse_program(write_program(tmp_path, f"{units} G90 G94\n{start}{arc}\nM30\n"), machine)
        points = program.tip[np.where(program.lines == 3)[0]]
        np.testing.assert_allclose(points[-1][:2], [2 * centre[0] + (r1 - r0), 0.0], atol=1e-12)  # the end exactly
        radius = np.hypot(points[:, 0] - centre[0], points[:, 1] - centre[1])
        assert np.all(np.diff(radius) > 0) and radius[-1] == pytest.approx(r1, abs=1e-9)  # a spiral out to it
    refused = [("G21", "G2 X10.03 Y0 I5 J0"),  # 0.03 mm > T and 0.6 % of r
               ("G21", "G2 X200.11 Y0 I100 J0"),  # 0.11 mm > T and 0.11 %
               ("G21", "G2 X10.2235 Y0 I5.08 J0")]  # the G20 arc's 0.0635 mm miss, in mm
    for units, arc in refused:
        with pytest.raises(FircncError, match=r":3: G2: the end point is not on the arc"):
            parse_program(write_program(tmp_path, f"{units} G90 G94\n{start}{arc}\nM30\n"), machine)
    # an R arc: half its chord at most 0.00127 mm (0.00005 in) longer than R, as in LinuxCNC
    parse_program(write_program(tmp_path, f"G21 G90 G94\n{start}G2 X10.0025 Y0 R5\nM30\n"), machine)
    with pytest.raises(FircncError, match=r":3: R5: radius 5 mm is too small"):
        parse_program(write_program(tmp_path, f"G21 G90 G94\n{start}G2 X10.003 Y0 R5\nM30\n"), machine)
    # the cap of 100 T (2.83 mm in G21) on a large radius, within 0.1 % of it either way
    assert not arc_radii_differ(5000.0, 5002.8) and arc_radii_differ(5000.0, 5002.9)
    assert not arc_radii_differ(1.0, 1.0 + 0.028) and arc_radii_differ(1.0, 1.0 + 0.0285)


def test_arcs_become_chords_on_the_arc(tmp_path):
    """Chord end points on the circle, chord midpoints within the chord tolerance of it but not
    needlessly close (fewest chords), the sense of G2/G3 seen from the plane's normal (G18: ZX),
    R > 0 the short arc and R < 0 the long one, a full circle, a helix (the normal axis linear
    in the angle), every arc ending exactly on its end point, the feed and tool axis kept."""
    from fircnc.gcode import ARC_CHORD_TOLERANCE

    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, ARCS), machine)
    way, line_of = program.tip, program.lines
    expected = {  # program line: centre (mm), in-plane axes, clockwise, sweep (rad), end point
        3: ((5.0, 5.0, 0.0), (0, 1), False, np.pi, (10, 10, 0)),
        4: ((10.0, 0.0, 0.0), (0, 1), True, -np.pi / 2, (20, 0, 0)),
        5: ((25.0, 0.0, 0.0), (0, 1), True, -2 * np.pi, (20, 0, 0)),
        6: ((25.0, 0.0, -2.5), (2, 0), False, None, (30, 0, -5)),
        8: ((25.0, 10.0, 0.0), (0, 1), False, np.pi, (20, 10, -3)),
    }

    def arc(line):
        rows = np.where(line_of == line)[0]
        return way[np.concatenate([[rows[0] - 1], rows])]

    for line, (centre, (a, b), clockwise, sweep, end) in expected.items():
        points = arc(line)
        np.testing.assert_allclose(points[-1], end, atol=1e-12)
        u = points[:, [a, b]] - np.array(centre)[[a, b]]
        radius = np.hypot(u[:, 0], u[:, 1])
        np.testing.assert_allclose(radius, radius[0], rtol=1e-9)
        mid = 0.5 * (u[1:] + u[:-1])
        sagitta = radius[0] - np.hypot(mid[:, 0], mid[:, 1])
        assert sagitta.max() <= ARC_CHORD_TOLERANCE + 1e-12
        turn = np.arctan2(u[:-1, 0] * u[1:, 1] - u[:-1, 1] * u[1:, 0], np.sum(u[:-1] * u[1:], axis=1))
        chords = len(turn)  # fewest: one chord fewer would stray further than the tolerance
        assert radius[0] * (1 - np.cos(abs(turn.sum()) / (2 * (chords - 1)))) > ARC_CHORD_TOLERANCE
        assert (turn < 0).all() if clockwise else (turn > 0).all()
        if sweep is not None:
            assert turn.sum() == pytest.approx(sweep, abs=1e-9)
    # G19 G2 R-8 from (30, 0, -5) to (30, 10, 0): the long way round, more than half a turn
    yz = arc(7)[:, [1, 2]]
    assert np.linalg.norm(np.diff(yz, axis=0), axis=1).sum() > 0.5 * np.pi * np.linalg.norm(yz[-1] - yz[0])
    # the helix (G91) descends 3 mm linearly in the angle
    helix = arc(8)
    angle = np.unwrap(np.arctan2(helix[:, 1] - 10.0, helix[:, 0] - 25.0))
    np.testing.assert_allclose(helix[:, 2], -3.0 * (angle - angle[0]) / np.pi, atol=1e-9)
    arc_moves = np.isin(program.move_lines, [3, 4, 5, 6, 7, 8])
    np.testing.assert_allclose(program.feed[arc_moves], 20.0)
    np.testing.assert_allclose(program.axis, np.tile([0.0, 0.0, 1.0], (len(program.axis), 1)))
    assert program.counts["arcs (G2/G3) as chords"] == 6


def test_post_processor_preamble_program_number_home_returns_and_g43(tmp_path, ac):
    """What Fanuc/Haas posts emit around the cut: an O program number alone on its line, G28
    home returns (with G91 on the same block), G43 H tool length, T M06, S M03. The program
    number and G28 are counted and ignored; G28's X Y Z are the point the machine goes home
    through, not a waypoint, and it stops the path there; the G91 of its block applies."""
    text = ("%\nO1234 (PART)\nG90 G94 G17 G21 G49 G40 G80\nG28 G91 Z0.\nG90\nT1 M06\nS12000 M03\n"
            "G54\nG00 X10. Y5. A0. C0.\nG43 Z50. H01 M08\nG01 Z5. F600.\nX12. Y5.\n"
            "G28 G91 Z20.\nX1.\nG90 X20. Y8.\nM30\n%\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    # the motion starts where G43 Z50 makes X Y Z known, not at X10 Y5 Z0
    np.testing.assert_allclose(prog.tip, [[10, 5, 50], [10, 5, 5], [12, 5, 5], [13, 5, 5], [20, 8, 5]])
    assert prog.counts["program numbers (O) ignored"] == 1
    assert prog.counts["home returns (G28/G30) ignored: stopped there"] == 2
    assert prog.exact_stop.tolist() == [False, True, False, False]  # the move before the G28


def test_siemens_fanuc_and_haas_controller_modes(tmp_path, ac):
    """Siemens: G71 (mm), TRAORI / TRAFOOF and CYCLE832(...) (the controller's transformation and
    compressor: fircnc plans the tool tip and axis itself), G642 blending (as G64, with the
    tolerances in force), G60 exact stop (as G61); Fanuc G05.1 Q1 and Haas G187 P1 E0.01 (their
    smoothing) ignored and counted; G9 an exact stop at the end of its block's move only; G53
    (machine coordinates) ignored with a stop, like G28."""
    text = ("N10 G17 G90 G71 G94\nN20 TRAORI\nN30 G642\nN40 CYCLE832(0.01,_ORI_FINISH,1)\nG05.1 Q1\n"
            "G187 P1 E0.01\nN50 G1 X0 Y0 Z0 A3=0 B3=0 C3=1 F600\nG9 X10\nX20\nX30\nG60 X40\nX50\n"
            "G642 X60\nG53 G0 Z0\nG1 X70\nTRAFOOF\nM30\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.tip[:, 0], [0, 10, 20, 30, 40, 50, 60, 70])
    assert prog.exact_stop.tolist() == [True, False, False, True, True, True, False]
    assert prog.counts["TRAORI (controller transformation or smoothing) ignored"] == 1
    assert prog.counts["CYCLE832 (controller transformation or smoothing) ignored"] == 1
    assert prog.counts["controller smoothing modes (G5, G5.1, G8, G187) ignored"] == 2
    assert prog.counts["machine-coordinate moves (G53) ignored: stopped there"] == 1


def test_siemens_units_of_lengths_and_feeds_and_tools_by_name(tmp_path, ac):
    """Siemens G70 turns lengths to inches and leaves feeds in mm/min; G700 turns both, G710 and
    G71 turn back (G20 as G700); a tool by name (T="BALL6") is ignored and counted as T words are."""
    text = ('N10 G90 G94 G71\nN20 T="BALL6" D1\nN30 G1 X0 Y0 Z0 I0 J0 K1 F600\nN40 G70 X1 F600\n'
            "N50 G700 X2 F600\nN60 G710 X80.8 F600\nN70 G20 X4 F600\nN80 G71 X120 F600\n")
    prog = parse_program(write_program(tmp_path, text), ac)
    np.testing.assert_allclose(prog.tip[:, 0], [0, 25.4, 50.8, 80.8, 101.6, 120])
    np.testing.assert_allclose(prog.feed * 60, [600, 600 * 25.4, 600, 600 * 25.4, 600])
    assert prog.counts["T words ignored"] == 1 and prog.counts["D words ignored"] == 1


def test_safe_start_cancels_haas_tcpc_and_absolute_arc_centres(tmp_path, ac):
    """A Fanuc/Haas safe-start line (G15 G69 G98 G91.1, Haas G234 TCPC and G254/G255 DWO, Fanuc
    G05 P10000 and G08 P1) is accepted and counted; G61.1 stops exactly like G61; after G90.1 an
    arc's I J are its absolute centre: the same chords as the offsets from the start."""
    head = "G21 G90 G94 G15 G69 G98 G91.1\nG234 G254\nG05 P10000\nG08 P1\nG1 X10 Y0 Z0 I0 J0 K1 F600\n"
    offsets = parse_program(write_program(tmp_path, head + "G3 X0 Y10 I-10 J0\nG1 G61.1 X-5\nX-8\nG255\n"), ac)
    absolute = parse_program(write_program(tmp_path, head + "G90.1\nG3 X0 Y10 I0 J0\nG1 G61.1 X-5\nX-8\n"), ac)
    np.testing.assert_array_equal(absolute.tip, offsets.tip)
    assert len(offsets.tip) > 10 and np.allclose(np.hypot(*offsets.tip[:-2, :2].T), 10)
    assert offsets.exact_stop[-2:].tolist() == [True, True]
    assert offsets.counts["controller smoothing modes (G5, G5.1, G8, G187) ignored"] == 2
    assert offsets.counts["dynamic work offsets (G254/G255, coordinates in the workpiece frame either way) ignored"] == 2
    for name in ("polar-coordinate cancels (G15)", "G69 cancels without a tilted plane",
                 "TCPC (G234, coordinates are the tool tip either way)"):
        assert offsets.counts[f"{name} ignored"] == 1


def test_positioning_blocks_before_x_y_z_are_known_set_the_start(tmp_path, ac):
    """A post's start (`G0 A0. C0.`, then `X30. Y0.`, then `G43.4 H1 Z20.`) starts the motion at
    X30 Y0 Z20 with the angles A0 C0, not at an origin the program never named (the old reading
    made a rapid from X0 Y0 Z0 across the part); a feed move before X Y Z are known starts where
    the held blocks left the tool, the axes not yet programmed 0, as before."""
    post = ("%\nG90 G94 G17\nG21\nG0 A10. C20.\nX30. Y0.\nG43.4 H1 Z20.\nG1 Z5. F1000.\nX40.\nM30\n")
    prog = parse_program(write_program(tmp_path, post), ac)
    np.testing.assert_allclose(prog.tip, [[30, 0, 20], [30, 0, 5], [40, 0, 5]])
    assert prog.lines[0] == 6  # the block that made X Y Z known
    np.testing.assert_allclose(np.degrees(prog.start_joints[3:]), [10, 20])
    assert prog.counts["positioning blocks before X Y Z were all known (the motion starts after them)"] == 2
    partial = parse_program(write_program(tmp_path, "G21 G90 G94\nG0 X5\nG1 Y5 F600\nX10\n"), ac)
    np.testing.assert_allclose(partial.tip, [[5, 0, 0], [5, 5, 0], [10, 5, 0]])
    circle = parse_program(write_program(tmp_path, "G21 G90 G94\nG0 X5 Y0\nG2 I-5 J0 F600\n"), ac)
    np.testing.assert_allclose(circle.tip[[0, -1]], [[5, 0, 0], [5, 0, 0]])  # a full circle from the held start
    assert len(circle.tip) > 10 and np.allclose(np.hypot(*circle.tip[:, :2].T), 5)
    whole = parse_program(write_program(tmp_path, "G21 G90 G94\nG0 X1 Y2 Z3\nG1 X5 F600\n"), ac)
    np.testing.assert_allclose(whole.tip, [[1, 2, 3], [5, 2, 3]])
    assert not any(k.startswith("positioning") for k in whole.counts)


_PIECES = ["X", "y", "Z", "I", "j", "K", "A", "C", "G", "M", "N", "F", "O", "o", "T", "A3=", "c3 =", 'T="B6"',
           "TRAORI", "#", "1", "-2", ".5", "1.", "+3.25", "..", "-", "e", "é", " ", "  ", "\t", "=", "_"]


@settings(max_examples=3000, deadline=None)
@given(st.lists(st.sampled_from(_PIECES), max_size=12))
def test_plain_block_reader_reads_what_the_general_one_does(pieces):
    """tokenize()'s one-regex reading of plain blocks gives the words (letter, value, text) the
    character-by-character reader gives, and the same error where that one fails."""
    text = "".join(pieces).strip()
    try:
        expected = _tokenize_general(text, "p.nc", 1)
    except FircncError as error:
        with pytest.raises(FircncError) as raised:
            tokenize(text, "p.nc", 1)
        assert str(raised.value) == str(error)
        return
    assert tokenize(text, "p.nc", 1) == expected


def test_rotary_angles_of_the_first_point_are_kept_as_the_start(tmp_path, ac):
    """A/C on the first point (or given again there before any move) are the program's start
    joints; a tool vector there, or angles only on later points, leave none."""
    def start(text):
        return parse_program(write_program(tmp_path, "G21 G90 G94\n" + text), ac).start_joints

    assert np.allclose(start("G0 X0 Y0 Z10 A0 C30\nG1 X10 A10 F600\n"), np.radians([0, 0, 0, 0, 30]))
    assert np.allclose(start("G0 X0 Y0 Z10\nG0 C-45\nG1 X10 A10 F600\n"), np.radians([0, 0, 0, 0, -45]))
    assert start("G0 X0 Y0 Z10 I0 J0 K1\nG1 X10 A10 C30 F600\n") is None
    assert start("G0 X0 Y0 Z10\nG1 X10 A10 C30 F600\n") is None


def _unwind_text() -> str:
    """A post's program for head-bc (C limited to +-360 deg by its cables): a circle with the tool
    tilted 20 deg and C following it 0 -> 360, a retract, the unwind G0 C0 (the same tool vector),
    the circle again."""
    lines = ["G21 G90 G94", "G0 X20 Y0 Z10 B20 C0", "G1 Z0 F1500"]
    for _ in range(2):
        lines += [f"G1 X{20 * np.cos(np.radians(a)):.4f} Y{20 * np.sin(np.radians(a)):.4f} C{a}"
                  for a in range(10, 370, 10)]
        lines += ["G0 Z20", "G0 C0", "G1 Z0"]
    return "\n".join(lines[:-2]) + "\nM30\n"


def test_moves_in_rotary_angles_follow_the_joint_path(tmp_path):
    """Rotary angles are joint positions moving together linearly (TCP mode, G43.4): where the
    tool axis of that path leaves the great circle between its ends by over 3e-4 rad, the move is
    the fewest chords along it (brute force: within 5 % of it, one fewer over it). The unwind G0 C0 after C360,
    which keeps the tool vector, sweeps it round the 20 deg cone backwards; a 1 deg step stays
    one move; an endless axis takes the short way (C1 after C359)."""
    from fircnc.rotary_chords import ROTARY_CHORD_TOLERANCE, ROTARY_RAPID_CHORD_TOLERANCE, rotary_path
    from fircnc.kinematics import forward_kinematics

    bc = load_machine("head-bc")
    prog = parse_program(write_program(tmp_path, _unwind_text()), bc)
    tilt = np.degrees(np.arccos(prog.axis[:, 2]))
    np.testing.assert_allclose(tilt, 20.0, atol=1e-9)  # every waypoint on the cone
    azimuth = np.unwrap(np.arctan2(prog.axis[:, 1], prog.axis[:, 0]))
    retract = np.where(prog.rapid)[0]
    turns = np.diff(azimuth)
    unwind = [k for k in range(len(prog.rapid)) if prog.rapid[k] and np.allclose(prog.tip[k], prog.tip[k + 1])]
    assert np.isclose(turns[unwind].sum(), -2 * np.pi) and (turns[unwind] < 0).all()  # backwards, once round
    assert len(retract) > len(unwind) > 1 and prog.counts["moves in rotary angles as chords along the joint path"] > 0

    def worst(before, after, n):  # brute force: the axis along the joint path against each chord's great circle
        s = np.linspace(0.0, 1.0, 40 * n + 1)
        q = np.zeros((len(s), 5))
        q[:, 3:] = before + s[:, None] * (after - before)
        axes = forward_kinematics(bc, q)[1]
        ends = axes[::40]
        out = 0.0
        for k in range(n):
            normal = np.cross(ends[k], ends[k + 1])
            normal /= np.linalg.norm(normal)
            out = max(out, float(np.abs(np.arcsin(axes[40 * k:40 * k + 41] @ normal)).max()))
        return out

    before, after = np.radians([0.0, 20.0]), np.radians([10.0, 20.0])  # (C, B): one step of the circle
    chords = len(rotary_path(bc, before, after, [3, 4]))
    assert chords > 1
    assert worst(before, after, chords) <= 1.05 * ROTARY_CHORD_TOLERANCE and worst(before, after, chords - 1) > ROTARY_CHORD_TOLERANCE
    # the unwind, a rapid: chords to ROTARY_RAPID_CHORD_TOLERANCE, the fewest
    wound, unwound = np.radians([360.0, 20.0]), np.radians([0.0, 20.0])
    assert len(unwind) == len(rotary_path(bc, wound, unwound, [3, 4], ROTARY_RAPID_CHORD_TOLERANCE))
    assert worst(wound, unwound, len(unwind)) <= 1.05 * ROTARY_RAPID_CHORD_TOLERANCE
    assert worst(wound, unwound, len(unwind) - 1) > ROTARY_RAPID_CHORD_TOLERANCE
    # the chords of a turn in place keep the tip exactly, and a block in X Y Z ends exactly where it says
    assert all(np.array_equal(prog.tip[k], prog.tip[k + 1]) for k in unwind)
    assert prog.tip[unwind[0]][2] == 20.0 and prog.tip[retract[0] + 1][2] == 20.0
    turn = parse_program(write_program(tmp_path, "G21 G90 G94\nG0 X0 Y0 Z4.7918 B20 C0\nG0 Z24.7918\nG0 C90\n"), bc)
    assert (turn.tip[1:, 2] == 24.7918).all() and turn.move_count > 2  # (4.7918 + 20.0 is 24.791800000000002)
    assert len(rotary_path(bc, before, np.radians([1.0, 20.0]), [3, 4])) == 1  # a CAM step: one move
    ac = load_machine("trunnion-ac")  # C endless: C1 after C359 turns +2 deg, one move
    prog = parse_program(write_program(tmp_path, "G21 G90 G94\nG0 X0 Y0 Z10 A20 C359\nG1 X1 C1 F600\n"), ac)
    assert prog.move_count == 1
    azimuth = np.degrees(np.arctan2(prog.axis[:, 0], prog.axis[:, 1]))
    assert np.isclose((azimuth[1] - azimuth[0]) % 360, 2.0) or np.isclose((azimuth[0] - azimuth[1]) % 360, 2.0)


def _dome_pass(feed: float, shift: float = 0.0) -> str:
    """:func:`fircnc.programs.dome_flip_pass` as a program's text."""
    from fircnc.programs import dome_flip_pass

    return "\n".join(dome_flip_pass(feed, shift)) + "\n"


@pytest.mark.parametrize("shift", [0.0, 0.1])
def test_a_post_s_flip_of_c_off_the_pole_is_taken_as_a_tool_vector(tmp_path, monkeypatch, shift):
    """The step that leaves the dome's top (B0 C180 -> B0.716 C0 in 0.5 mm at F2000, 15 ms) would
    turn C 180 deg along its joint path, which the chords follow by slowing the step hundreds of
    times; its free axis's turn takes over POLE_TURN_GAIN times the step (1.9 s on a quintic at
    C's limits), and one great circle stays within the orientation tolerance of the joint path's
    axes, so the step is one move, a tool vector, counted with its warning: the pass at most half
    as long as with the chords (the joints go on through the pole on the other solution, B
    through 0 with C held, not turned), every sample within bounds (brute force). At F20 the step
    lasts 1.5 s, C's turn fits it, and the chords stay. So too where the steps pass 0.1 mm beside
    the top (C flips between axes 0.0025 and 0.01 rad from the pole)."""
    from conftest import assert_within_bounds
    from fircnc.gcode import POLE_FLIP_COUNT
    from fircnc.pipeline import interpolate
    import fircnc.rotary_chords as rotary_chords

    bc = load_machine("head-bc")
    fast = write_program(tmp_path, _dome_pass(2000, shift), "fast.nc")
    prog = parse_program(fast, bc)
    flip = int(np.flatnonzero((prog.tip[:-1, 0] < 1e-9) & (prog.tip[1:, 0] > 1e-9))[0])  # the step off the top
    steps = len(np.arange(-5.0 + shift, 5.0 + 1e-9, 0.5)) - 1
    assert prog.move_count == steps and prog.counts[POLE_FLIP_COUNT] == 1
    assert np.count_nonzero(prog.move_lines == prog.move_lines[flip]) == 1
    turned = interpolate(fast, bc)
    assert_within_bounds(turned.trajectory, turned.program, bc, turned.options)
    c_turn = np.ptp(np.degrees(turned.trajectory.joints[:, bc.index("C")]))
    b_end = np.degrees(turned.trajectory.joints[-1, bc.index("B")])
    x_end = prog.tip[-1, 0]
    assert c_turn < 1.0 and b_end == pytest.approx(-math.degrees(math.asin(x_end / 40.0)), abs=1e-3)  # (4 decimals)
    with monkeypatch.context() as patched:
        patched.setattr(rotary_chords, "POLE_TURN_GAIN", math.inf)
        chorded = interpolate(fast, bc)
    assert chorded.program.move_count > steps
    assert turned.trajectory.t[-1] <= 0.5 * chorded.trajectory.t[-1], (turned.trajectory.t[-1], chorded.trajectory.t[-1])
    slow = parse_program(write_program(tmp_path, _dome_pass(20, shift), "slow.nc"), bc)
    assert slow.move_count > steps and POLE_FLIP_COUNT not in slow.counts


@pytest.mark.parametrize("end", ["G0 B-30 C-90", "G0 B-25 C-90", "G1 X50 B-30 C-90 F3000"])
def test_a_move_in_rotary_angles_through_the_pole_ends_a_chord_on_it(tmp_path, end):
    """A B/C head's move from B30 to B-30 (or -25) with C turning passes the tool axis through the
    pole: one chord ends on it (the planner's great circles meet the pole on meridians) and the
    chords beside it turn C by at most POLE_KINK, so the turn of C between the meridians, taken
    while the tool axis stands on the pole, is small; the tips run on their line at each chord's
    share of the joint path (the joints turning together linearly); the plan keeps every bound
    (brute force). Fails where the equal chords are kept (C turns 7.5 deg on each, 2.4 on a G1's).
    On a table whose C carries the workpiece (trunnion-bc-offset) the chords stay equal."""
    from conftest import assert_within_bounds
    from fircnc.kinematics import forward_kinematics
    from fircnc.pipeline import interpolate
    from fircnc.rotary_chords import POLE_KINK

    bc = load_machine("head-bc")
    path = write_program(tmp_path, f"G21 G90\nG0 X0 Y0 Z50 B30 C0\n{end}\nM30\n")
    prog = parse_program(path, bc)
    way_b = np.degrees(np.arcsin(np.clip(np.hypot(prog.axis[:, 0], prog.axis[:, 1]), 0, 1)))  # |B| of each waypoint
    on_pole = np.flatnonzero(way_b < 1e-6)
    assert len(on_pole) == 1 and 0 < on_pole[0] < prog.move_count
    # the joint path: B and C linear in its parameter; each waypoint's share from its B
    b_end = -25.0 if "B-25" in end else -30.0
    share = np.where(np.arange(len(way_b)) < on_pole[0], 30.0 - way_b, 30.0 + way_b) / (30.0 - b_end)
    share[on_pole[0]] = 30.0 / (30.0 - b_end)
    q = np.zeros((len(share), 5))
    q[:, 3] = np.radians(-90.0 * share)
    q[:, 4] = np.radians(30.0 + (b_end - 30.0) * share)
    np.testing.assert_allclose(forward_kinematics(bc, q)[1], prog.axis, atol=1e-9)  # on the joint path
    k = on_pole[0]
    assert abs(q[k + 1, 3] - q[k, 3]) <= POLE_KINK + 1e-12 and abs(q[k, 3] - q[k - 1, 3]) <= POLE_KINK + 1e-12
    tip_end = np.array([50.0, 0.0, 50.0]) if "X50" in end else np.array([0.0, 0.0, 50.0])
    np.testing.assert_allclose(prog.tip, np.array([0.0, 0.0, 50.0]) + share[:, None] * (tip_end - [0.0, 0.0, 50.0]),
                               atol=1e-9)
    run = interpolate(path, bc)
    assert_within_bounds(run.trajectory, prog, bc, run.options)
    if "B-25" in end:  # a table's free axis (trunnion-bc-offset's C) keeps the equal chords, none on the pole
        table = load_machine("trunnion-bc-offset")
        on_table = parse_program(path, table)
        assert np.hypot(on_table.axis[:, 0], on_table.axis[:, 1]).min() > 1e-3


def test_a_joint_out_of_range_is_named_at_its_farthest(tmp_path):
    """The range error gives the joint's farthest value beyond its range (not the first sample
    out, a hair over: "110.0000 deg beyond 110 deg"): here B on head-bc, whose tool vectors
    (I J K) are those of B100 (its limit) at C0, C40, C80, C120: the great circle between two of
    them, the program's own path, passes B100 even at an exact stop."""
    from fircnc.kinematics import forward_kinematics
    from fircnc.pipeline import interpolate

    machine = load_machine("head-bc")
    q = np.zeros((4, len(machine.joints)))
    q[:, machine.index("B")] = np.radians(100.0)
    q[:, machine.index("C")] = np.radians([0.0, 40.0, 80.0, 120.0])
    axes = forward_kinematics(machine, q)[1]
    text = "G21 G90 G94\n" + "\n".join(f"G1 X{5 * k} Y0 Z5 I{a[0]:.9f} J{a[1]:.9f} K{a[2]:.9f} F1500"
                                        for k, a in enumerate(axes)) + "\n"
    with pytest.raises(FircncError) as raised:
        interpolate(write_program(tmp_path, text), "head-bc")
    value = float(str(raised.value).split(": ")[-1].split(" deg")[0])
    assert "joint B leaves its range" in str(raised.value) and value > 100.0005


def test_a_tool_vector_program_winding_past_a_range_says_so(tmp_path):
    """Tool vectors whose azimuth turns 0.2 rad a move, 119 moves (3.8 turns), on head-bc (C
    +-360 deg): each move takes the short way, so C winds past its range. The error names the
    line and says why: a whole turn less would be in range (unlike a joint at the end of its
    reach, as B above)."""
    from fircnc.errors import FircncError
    from fircnc.pipeline import interpolate

    tilt = 0.2
    rows = [f"X{0.3 * k:.3f} I{np.sin(tilt) * np.cos(0.2 * k):.6f} J{np.sin(tilt) * np.sin(0.2 * k):.6f} "
            f"K{np.cos(tilt):.6f}" for k in range(1, 120)]
    text = "G21 G90 G94\nG1 X0 Y0 Z0 I0.198669 J0 K0.980067 F1500\n" + "\n".join(rows) + "\n"
    with pytest.raises(FircncError) as raised:
        interpolate(write_program(tmp_path, text), "head-bc")
    message = str(raised.value)
    assert "joint C leaves its range" in message and "wind it round further than its range" in message
    line = int(re.search(r":(\d+): joint", message).group(1))
    value = float(message.split("s: ")[1].split(" deg")[0])
    assert value > 360.0 and abs(value - 360.0 * round(value / 360.0)) < 360.0  # a turn less is inside
    assert 3 <= line <= 121  # a line of the program's moves


def test_a_posted_unwind_plans_from_the_programmed_angles(tmp_path):
    """The unwind program starts at the programmed C0 and winds 0 -> 360, back to 0 and to 360
    again, inside C's range (the unwind dropped as a zero-length move, the plan started at
    C = -360 to fit both circles: a 360 deg jump from where the program put the machine)."""
    from fircnc.pipeline import interpolate

    it = interpolate(write_program(tmp_path, _unwind_text()), "head-bc")
    c = np.degrees(it.trajectory.joints[:, 3])
    assert abs(c[0]) < 1e-9 and abs(c[-1] - 360.0) < 1e-6 and c.min() > -1e-6 and c.max() < 360.0 + 1e-6
    low = np.where(c < 1.0)[0]
    assert low.min() == 0 and (np.diff(c) < -1e-6).any() and (c[low.max():] > -1e-6).all()
    assert it.summary.tip_error <= it.options.position_tolerance and it.summary.axis_error <= it.options.orientation_tolerance


@pytest.mark.parametrize("name", ["trunnion-ac", "head-bc", "nutating-45", "mixed-bc", "trunnion-bc-offset"])
def test_small_rotary_turns_stay_one_move_within_the_tolerance(name):
    """Turns whose sum is within the bound (sum^2 / 4 <= tolerance) stay one move without the
    kinematics being evaluated, and any turn kept as one move (up to 5x that sum, where the
    kinematics decide) stays within the chord tolerance by brute force (the joint path's tool
    axis sampled finely, its angle to the plane of the great circle through its ends), on every
    machine, from random angles inside the ranges (clear of their ends, where the chords are
    kept inside: test_range_ends): a bound too loose keeps turns that stray."""
    from fircnc.rotary_chords import ROTARY_CHORD_TOLERANCE, rotary_path
    from fircnc.kinematics import forward_kinematics

    machine = load_machine(name)
    rot = [i for i, j in enumerate(machine.joints) if j.is_rotary]
    low, high = machine.ranges()
    rng = np.random.default_rng(3)
    limit = 2.0 * np.sqrt(ROTARY_CHORD_TOLERANCE)
    for _ in range(300):
        before = rng.uniform(np.maximum(low[rot] + 0.2, -1.5), np.minimum(high[rot] - 0.2, 1.5))
        turn = rng.normal(size=2)
        share = rng.uniform(0.5, 5.0)
        turn *= share * limit / np.abs(turn).sum()
        chords = len(rotary_path(machine, before, before + turn, rot))
        if share <= 1.0:
            assert chords == 1
        if chords > 1:
            continue
        s = np.linspace(0.0, 1.0, 201)
        q = np.zeros((len(s), len(machine.joints)))
        q[:, rot] = before + s[:, None] * turn
        axes = forward_kinematics(machine, q)[1]
        normal = np.cross(axes[0], axes[-1])
        if np.linalg.norm(normal) < 1e-12:
            continue
        normal /= np.linalg.norm(normal)
        assert np.abs(np.arcsin(np.clip(axes @ normal, -1, 1))).max() <= 1.05 * ROTARY_CHORD_TOLERANCE


FOLD_KEY = "moves in rotary angles across the head's fold"


@pytest.mark.parametrize("machine_name, moves, crosses", [
    ("nutating-45", "G1 B170\nG1 B190\n", True),  # B through 180: the widest tilt, where both solutions meet
    ("nutating-45", "G1 B-170 C10\nG1 B-190 C40\n", True),
    ("nutating-45", "G1 B150\nG1 B178\n", False),  # up to the fold, not across it
    ("nutating-45", "G1 B20\nG1 B-20\n", False),  # across the pole (B0): the free axis is bridged
    ("head-bc", "G1 B-10\nG1 B10 C30\n", False),  # across the pole
    ("trunnion-ac", "G1 A-10 C0\nG1 A20 C90\n", False),
])
def test_moves_in_rotary_angles_across_a_fold_are_counted(tmp_path, machine_name, moves, crosses):
    """A move in rotary angles whose joints pass from one solution of its tool axis to the other
    away from a pole (a nutating head's B180) is counted with a warning: the planner follows the
    tool axis there. At a pole the solutions change over as programmed, and nothing is counted."""
    machine = load_machine(machine_name)
    path = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z50 F1200\n" + moves)
    program = parse_program(path, machine)
    counted = sum(v for k, v in program.counts.items() if k.startswith(FOLD_KEY))
    assert counted == (1 if crosses else 0), program.counts


def test_the_joints_past_a_fold_follow_the_tool_axis_onto_the_other_solution(tmp_path):
    """What the warning says: across nutating-45's fold the planned joints end on the other
    solution (B back under 180 with C turned), with the programmed tool axis, not the programmed
    B190 C0; the start stays on the programmed solution."""
    from fircnc.kinematics import forward_kinematics
    from fircnc.pipeline import interpolate

    machine = load_machine("nutating-45")
    path = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z50 B170 C0 F1200\nG1 X5 B190\n")
    run = interpolate(path, machine)
    joints = run.trajectory.joints
    b, c = np.degrees(joints[-1, 4]), np.degrees(joints[-1, 3])
    assert abs(np.degrees(joints[0, 4]) - 170) < 1e-6
    assert b < 180 and abs(b - 170) < 1e-3 and abs(c) > 1.0  # not B190 C0
    q = np.zeros(5)
    q[4] = np.radians(190)
    programmed_axis = forward_kinematics(machine, q[None])[1][0]
    assert np.degrees(np.arccos(np.clip(forward_kinematics(machine, joints[-1:])[1][0] @ programmed_axis, -1, 1))) < 1e-6
