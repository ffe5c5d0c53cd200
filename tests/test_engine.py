"""The streaming engine: lazy reading, bounded read-ahead, and seams that match up."""

import re
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_within_bounds, fd_ratios, write_program
from fircnc.engine import LOOKAHEAD_MOVES, LOOKAHEAD_WINDOWS, SEAM_REACH, stream_plan
from fircnc.gcode import iter_program, parse_program
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions


def tilted_line_program(moves: int) -> str:
    """Short moves along a gentle wave, the tool tilted 0.3 rad (clear of any singularity)."""
    lines = ["G21 G90 G94", "G1 X0 Y0 Z0 I0.29552 J0 K0.95534 F1800"]
    for k in range(1, moves + 1):
        lines.append(f"X{0.5 * k:.4f} Y{2 * np.sin(0.05 * k):.4f}")
    return "\n".join(lines) + "\n"


def test_reads_lazily_and_boundedly(tmp_path):
    machine = load_machine("trunnion-ac")
    path = write_program(tmp_path, tilted_line_program(3000))
    window, piece = 20, 50
    read = []

    def pieces():
        for p in iter_program(path, machine, piece_moves=piece):
            read.append(p.move_count)
            yield p

    options = PlanOptions.for_machine(machine, window=window)
    committed = 0
    for n, block in enumerate(stream_plan(pieces(), machine, options)):
        committed += len(block.pulse)
        ahead = sum(read) - committed
        # the start looks ahead for the rotary turns; later windows need only a window and its seam reach
        assert ahead <= max(LOOKAHEAD_WINDOWS * window, LOOKAHEAD_MOVES, (SEAM_REACH + 1) * window) + 2 * piece
        if n == 4:
            break
    assert sum(read) < 3000  # not the whole program
    assert committed >= 4 * window // 2


def test_blocks_join_into_one_motion(tmp_path):
    """Consecutive blocks: ticks contiguous, committed moves and corners counted once, and the
    motion continuous across every seam (no jump beyond the joint velocity limit)."""
    machine = load_machine("trunnion-ac")
    path = write_program(tmp_path, tilted_line_program(120))
    options = PlanOptions.for_machine(machine, window=10)
    blocks = list(stream_plan(iter_program(path, machine, piece_moves=7), machine, options))
    assert len(blocks) >= 5
    t = np.concatenate([b.t for b in blocks])
    np.testing.assert_array_equal(np.rint(t * 1000), np.arange(len(t)))
    assert sum(len(b.pulse) for b in blocks) == 120
    assert sum(len(b.overlap) for b in blocks) == 119
    assert [b.first_move for b in blocks] == list(np.cumsum([0] + [len(b.pulse) for b in blocks[:-1]]))
    joints = np.concatenate([b.joints for b in blocks])
    step = np.abs(np.diff(joints, axis=0)) * 1000.0 / machine.limit_table()[:, 0]
    assert step.max() <= 1.0 + 1e-6


def test_feed_scaling_slows_no_move_more_than_its_limits_need(tmp_path):
    """A move slowed for its limits ends near one of them (a step that overshot is bisected back):
    a move passing close to the singularity once ended at a tenth of the feed it could have."""
    from fircnc.fir import FirChain
    from fircnc.measure import limit_ratio_series
    from fircnc.feed_scaling import move_limit_ratios
    from fircnc.exact_stop import BRACKET_WIDTH
    from fircnc.planner import PlanOptions, plan_window, programmed_pulses, waypoints_pq
    from fircnc.trajectory import Plan, active_range, layout, sample

    machine = load_machine("mixed-bc")
    path = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 I0 J0 K1 F3000\n"
                                   "X-1.7957 Y-33.1961 Z-4.7116 I0 J0 K1\nX-2.8220 Y-52.1683 Z-4.7116 I0.000706 J0 K1\n"
                                   "X-32.6231 Y-15.6090 Z-14.9352 I0.042578 J0.330599 K0.942811\n")
    from fircnc.gcode import parse_program

    program = parse_program(path, machine)
    options = PlanOptions.for_machine(machine)
    result = plan_window(program, machine, options)
    fir = FirChain(options.fir_delays)
    way = waypoints_pq(program, options.tool_offset)
    pulse = result.exact_stop_pulse
    plan = Plan(way, layout(pulse, np.zeros(len(pulse) - 1), program.dwell, fir.total_delay), pulse,
                np.zeros(len(pulse) - 1), fir, options.tool_offset, program.move_lines, program.feed)
    # (the bisection stops once the scale is known within BRACKET_WIDTH)
    slowed = pulse > programmed_pulses(program, machine, way) * BRACKET_WIDTH * 1.001
    assert slowed.any()
    traj = sample(plan, machine, options.servo_rate, singular_cone=options.cone(np.array([0.02])))
    first, stop = active_range(plan, traj.t)
    worst = move_limit_ratios(limit_ratio_series(machine, traj.joints, options.servo_rate), first, stop,
                              len(pulse)).max(axis=1)
    assert np.all(worst <= 1.0 + 1e-6)
    assert np.all(worst[slowed] >= 0.95), worst


def test_an_axis_no_rotary_setting_reaches_is_a_one_line_error(tmp_path):
    from click.testing import CliRunner

    from fircnc.cli import main

    path = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 I0 J0 K1 F600\nX10 I0 J0 K-1\n")
    result = CliRunner().invoke(main, ["interpolate", str(path), "-m", "nutating-45", "-o", str(tmp_path / "o.csv")])
    assert result.exit_code == 2 and result.output.startswith(f"{path}:3: ") and "Traceback" not in result.output
    assert not (tmp_path / "o.csv").exists()


def test_an_over_limit_sample_takes_the_cheaper_repair():
    """A sample 50 % over a limit while short moves are under way is repaired by feed (a cut of
    1.5 costs 0.5 x their 40 ms of pulses, less than their corners' overlaps); the same sample
    between long moves shortens the corner's overlap instead; a committed move cannot be slowed."""
    from fircnc.repair import LIMIT_SHRINK, limit_shrink

    ratios = np.zeros((1, 3, 5))
    ratios[0, 2, 0] = 1.5  # jerk of the first joint
    first, stop = np.array([1]), np.array([3])  # moves 1 and 2 under way, corners 0..2 near
    overlap = np.full(3, 0.15)
    order = np.ones(4)
    short = np.array([0.02, 0.02, 0.02, 0.02])
    factor, by_feed = limit_shrink(ratios, first, stop, short, overlap, np.ones(3), order)
    assert by_feed[0] and np.all(factor == 1.0)
    long = np.array([2.0, 2.0, 2.0, 2.0])
    factor, by_feed = limit_shrink(ratios, first, stop, long, overlap, np.ones(3), order)
    assert not by_feed[0] and np.all(factor[:3] == LIMIT_SHRINK)
    committed = np.array([0.02, np.inf, 0.02, 0.02])
    factor, by_feed = limit_shrink(ratios, first, stop, committed, overlap, np.ones(3), order)
    assert not by_feed[0]
    # a move whose feed cuts have hardly helped (exponent 0.25): the feed cut costs 1.5^4 - 1
    factor, by_feed = limit_shrink(ratios, first, stop, np.full(4, 0.1), overlap, np.ones(3), np.full(4, 0.25))
    assert not by_feed[0]
    factor, by_feed = limit_shrink(ratios, first, stop, np.full(4, 0.1), overlap, np.ones(3), order)
    assert by_feed[0]  # 0.5 x 0.2 s = 0.1 s < 0.45 s of overlaps


def test_a_sample_near_stiff_corners_only_takes_the_feed_cut():
    """Between long moves a blend shorter would be cheaper than the feed cut, but where the corners
    near are stiff (a shorter blend there made the limits worse) the feed is cut and they keep
    their overlaps; with one corner pliant, only that one is shortened."""
    from fircnc.repair import LIMIT_SHRINK, limit_shrink

    ratios = np.zeros((1, 3, 5))
    ratios[0, 2, 0] = 1.5
    first, stop = np.array([1]), np.array([3])  # corners 0..2 near
    long, overlap, order = np.full(4, 2.0), np.full(3, 0.15), np.ones(4)
    factor, by_feed = limit_shrink(ratios, first, stop, long, overlap, np.ones(3), order, np.ones(3, dtype=bool))
    assert by_feed[0] and np.all(factor == 1.0)
    factor, by_feed = limit_shrink(ratios, first, stop, long, overlap, np.ones(3), order,
                                    np.array([True, False, True]))
    assert not by_feed[0] and factor.tolist() == [1.0, LIMIT_SHRINK, 1.0]


def test_joint_smooth_corners_are_those_where_the_joint_chords_turn_little():
    """Chords of one joint line (a rotary sweep) are smooth; a reversal is not, nor a right angle
    of the joints in units of their velocity limits (a second of X at its limit, then a second of
    B), nor the last corner (its second chord unknown)."""
    from fircnc.repair import joint_smooth_corners

    machine = load_machine("head-bc")
    v = machine.limit_table()[:, 0]
    step = np.zeros(5)
    step[4] = 0.2
    sweep = np.cumsum(np.vstack([np.zeros(5)] + [step] * 5), axis=0)  # B (X Y Z C B)
    assert joint_smooth_corners(sweep, machine).tolist() == [True, True, True, True, False]
    back = np.vstack([sweep[:3], sweep[1:2], sweep[:1]])  # C forward twice, then back twice
    assert joint_smooth_corners(back, machine).tolist() == [True, False, True, False]
    turn = np.zeros((4, 5))
    turn[1, 0] = v[0]  # one second of X, then one second of B: a right angle in limit units
    turn[2:, 0], turn[2, 4], turn[3, 4] = v[0], v[4], 2 * v[4]
    assert joint_smooth_corners(turn, machine).tolist() == [False, True, False]


def test_a_rotary_sweep_in_chords_keeps_its_blends_where_a_shorter_one_raises_the_jerk(tmp_path):
    """C turning 370 deg at B2.68 on head-bc, as chords of its joint path in one window: shortening
    one chord corner for the C jerk put the corner beside it 1.85x over, a pass at a time, until
    every corner stopped exactly (11.03 s, its exact stop). The corner whose shorter blend made
    the limits worse takes its blend back and the feed is cut instead: every corner blended, far
    faster than the exact stop, within bounds by brute force."""
    from fircnc.engine import plan_program

    machine = load_machine("head-bc")
    path = write_program(tmp_path, "G21 G90 G94\nG0 X0 Y0 Z5 C9.548 B2.680\nG1 Z0 F600\n"
                                   "G1 X0 Y0 Z5 C-360 B2.680\nG1 X0 Y0 Z5 C-360 B-100\nM30\n")
    program = parse_program(path, machine)
    options = PlanOptions.for_machine(machine)
    result = plan_program(program, machine, options)
    assert program.move_count > 20  # the sweep became chords
    assert np.all(result.plan.overlap > 0)
    assert result.plan.duration < 0.7 * result.exact_stop_duration
    assert_within_bounds(result.trajectory, program, machine, options)


def test_the_fir_width_model_brings_a_straight_move_to_its_limit_in_one_step(tmp_path):
    """For straight joint motion the box-chain model of rest_to_rest_step is exact: from the
    ratios measured at the programmed feed, one step lands the measured peak at the aim, both for
    a long move (its pulse the widest box) and a short one (shorter than the filters, but several
    servo periods long: the finite differences of a pulse of one or two periods read low)."""
    from fircnc.fir import FirChain
    from fircnc.gcode import parse_program
    from fircnc.feed_scaling import rest_to_rest_ratios, rest_to_rest_step
    from fircnc.planner import programmed_pulses, waypoints_pq
    from fircnc.trajectory import Plan, layout

    machine = load_machine("trunnion-ac")
    fir = FirChain((0.1, 0.06))
    for length in (40.0, 3.0):
        path = write_program(tmp_path, f"G21 G90 G94\nG1 X0 Y0 Z0 I0 J0 K1 F12000\nX{length}\n")
        program = parse_program(path, machine)
        way = waypoints_pq(program, 1.0)

        def ratios(pulse):
            plan = Plan(way, layout(pulse, np.zeros(0), program.dwell, fir.total_delay), pulse, np.zeros(0), fir, 1.0,
                        program.move_lines, program.feed)
            return rest_to_rest_ratios(plan, np.array([0]), machine, 1000.0, 0.0, np.zeros((1, 5)))[0]

        pulse = programmed_pulses(program, machine, way)
        before = ratios(pulse)
        assert before.max() > 1.5  # 200 mm/s programmed against 30 mm/s
        alpha = rest_to_rest_step(before, pulse, fir.delays, aim=0.98)
        after = ratios(pulse * alpha).max()
        assert 0.98 * 0.99 <= after <= 0.98 * 1.01, (length, before, alpha, after)


@pytest.mark.parametrize("window", [10, 400])
def test_rapids_that_blend_run_on_the_machine_s_rapid_filters(tmp_path, window):
    """head-bc's ``rapid_fir: auto``: T1 = V / A and T2 = A / J, the largest over its joints, are
    C's 180 deg/s over 1500 deg/s^2 and every joint's 1 / 20 s in its file (0.12 s, 0.05 s). The
    chords of a 360 deg unwind at B30 after a cut run on them, the cut on the machine's 60 + 30
    ms; the unwind takes at most 90 % of its time on the machine's filters (its chords' ramps
    through 90 ms of filters need the feed cut), and both plans keep every bound (brute force),
    also in windows of 10 moves (rapids committed on their filters at each seam; in windows of
    3 or 5 moves the unwind is slower on them, 6.52 against 5.92 s)."""
    from conftest import machine_dict
    from fircnc.machine import machine_from_dict
    from fircnc.pipeline import interpolate

    machine = load_machine("head-bc")
    assert machine.controller.rapid_fir == pytest.approx((180.0 / 1500.0, 1.0 / 20.0))
    data = machine_dict("head-bc")
    del data["controller"]["rapid_fir"]
    plain = machine_from_dict(data, where="head-bc without rapid_fir")
    assert plain.controller.rapid_fir is None
    table = machine_dict("trunnion-ac")  # V / A 0.1 s (A, C), A / J 0.05 s: under its fir's 60 ms, kept
    table["controller"]["rapid_fir"] = "auto"
    assert machine_from_dict(table, where="trunnion-ac").controller.rapid_fir == pytest.approx((0.1, 0.06))
    path = write_program(tmp_path, "G21 G90\nG0 X0 Y0 Z50 B30 C0\nG1 X5 F1000\nG0 C360\nM30\n")
    fast, slow = interpolate(path, machine, window=window), interpolate(path, plain, window=window)
    plan = fast.result.plan
    unwind = plan.lines == 4
    assert unwind.sum() > 10 and plan.move_delays is not None
    np.testing.assert_allclose(plan.move_delays[unwind], np.tile([0.12, 0.05], (int(unwind.sum()), 1)))
    np.testing.assert_allclose(plan.move_delays[plan.lines == 3], [[0.06, 0.03]])
    unwind_time = [p.end[p.lines == 4].max() - p.start[p.lines == 4].min() for p in (plan, slow.result.plan)]
    assert unwind_time[0] <= 0.9 * unwind_time[1], unwind_time
    for interp in (fast, slow):
        assert_within_bounds(interp.trajectory, interp.program, interp.machine, interp.options)


@pytest.mark.parametrize("window", [2, 400])
def test_rest_to_rest_moves_take_their_own_filters(tmp_path, window):
    """Moves with exact stops on both sides (here G61, and a G0 rapid between stops) run on their
    own shortest filters: faster than on the machine's fixed ones, every joint within its limits
    (brute-force differences), and a long straight rapid reaches its joint's velocity,
    acceleration and jerk limits together (the double-S profile, as time-optimal as one axis can be)."""
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-ac")
    path = write_program(tmp_path, "G21 G90 G94 G61\nG0 X0 Y0 Z0 I0 J0 K1\nG0 X150\n"
                                   "G1 X160 Y5 F1200\nX150 Y20 I0.1 J0 K0.995\nY30 Z2\n")
    own = interpolate(path, machine, window=window)  # window 2: committed own filters at every seam
    fixed = interpolate(path, machine, own_filters=False, window=window)
    assert own.result.plan.duration < fixed.result.plan.duration - 0.05 * len(own.result.plan.pulse)
    for interp in (own, fixed):
        ratios = fd_ratios(interp.trajectory.joints * machine.user_scale, 1000.0, machine)
        assert ratios.max() <= 1.0 + 1e-6
        assert interp.result.tip_error.max() <= 1e-9  # exact stops: through every corner
        np.testing.assert_array_equal(np.rint(interp.trajectory.t * 1000.0), np.arange(len(interp.trajectory.t)))
    plan = own.result.plan
    assert plan.delays is not None and not np.allclose(plan.delays, machine.controller.fir_delays)
    rapid = (own.trajectory.t >= plan.start[0]) & (own.trajectory.t <= plan.end[0])
    joints = own.trajectory.joints[rapid]
    moving = int(np.argmax(np.abs(joints[-1] - joints[0])))  # X or Y, as the free C axis stands
    peaks = fd_ratios(joints * machine.user_scale, 1000.0, machine)[:, moving]
    assert (peaks >= 0.97).all(), peaks


def test_fixed_filters_on_the_command_line(tmp_path):
    """--fixed-filters keeps the paper's scheme: the same G61 program takes longer than by default."""
    import re

    from click.testing import CliRunner
    from fircnc.cli import main

    path = write_program(tmp_path, "G21 G90 G94 G61\nG1 X0 Y0 Z0 I0 J0 K1 F1200\nX20\nY20\nX0\n")
    cycles = []
    for flag in ([], ["--fixed-filters"]):
        result = CliRunner().invoke(main, ["interpolate", str(path), "-o", str(tmp_path / "out.csv"), *flag])
        assert result.exit_code == 0, result.output
        cycles.append(float(re.search(r"cycle\s+([0-9.]+) s", result.output).group(1)))
    assert cycles[0] < cycles[1] - 0.1  # three stops, each ramping on 160 ms of fixed filters


def test_small_windows_put_their_seams_clear_of_a_bridged_free_axis():
    """A program that is often near the pole: with 10-move windows no clear seam lies within four
    windows, and a seam cut where the free axis is bridged did not join up ("did not meet the
    tolerances and limits"); windows now reach up to 200 moves for a clear seam."""
    from pathlib import Path

    from fircnc.engine import plan_program
    from fircnc.gcode import parse_program

    machine = load_machine("trunnion-ac")
    program = parse_program(Path(__file__).parent / "data" / "near-pole-seams.nc", machine)
    options = PlanOptions.for_machine(machine, tolerance_mode="corner", window=10)
    result = plan_program(program, machine, options)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    np.testing.assert_array_equal(np.rint(traj.t * options.servo_rate), np.arange(len(traj.t)))


@pytest.mark.parametrize("window", [3, 10])
def test_a_nearly_stopped_seam_corner_stops_fully(window):
    """Tiny head-bc moves with large tilt changes near the pole, in small windows: the corner at
    a seam was shortened to a few % of its overlap, then only the feed was cut, which the
    committed tail did not answer ("did not meet the tolerances and limits in 60 passes");
    nearly stopped corners now stop fully."""
    from pathlib import Path

    from fircnc.engine import plan_program
    from fircnc.gcode import parse_program

    machine = load_machine("head-bc")
    program = parse_program(Path(__file__).parent / "data" / "head-bc-seam-corner.nc", machine)
    options = PlanOptions.for_machine(machine, tolerance_mode="contour", window=window)
    traj = plan_program(program, machine, options).trajectory
    assert_within_bounds(traj, program, machine, options)


def test_the_exact_stop_on_own_filters_is_kept_where_it_beats_the_blend():
    """Near the pole of a head-bc the rest-to-rest feeds on the machine's filters are about 3x
    slower than on each move's own filters; the own-filter exact stop, measured in sequence, was
    over a limit after its four stretches (a bridged free axis answers the stretch weakly, and a
    velocity there only in whole ticks), so the 3x slower blend was kept. The stretches now learn
    each move's answer and stretch a stalled one by two ticks: the cycle is within 1 % of the
    --tolerance 0 run's (which reaches the exact stop by another repair path)."""
    from pathlib import Path

    from fircnc.engine import plan_program
    from fircnc.gcode import parse_program

    machine = load_machine("head-bc")
    program = parse_program(Path(__file__).parent / "data" / "head-bc-near-pole-stops.nc", machine)
    # without the turns at rest on pole waypoints, which spare this program most of its slow moves
    blended = plan_program(program, machine, PlanOptions.for_machine(machine, tolerance_mode="contour",
                                                                     pole_turns=False))
    stopped = plan_program(program, machine, PlanOptions.for_machine(machine, tolerance_mode="contour",
                                                                     position_tolerance=0.0, pole_turns=False))
    assert blended.plan.duration <= 1.01 * stopped.plan.duration


def _plan_data(machine_name: str, data_file: str, **options):
    """A program of tests/data planned whole on a bundled machine: (result, program, machine, options)."""
    from fircnc.engine import plan_program
    from fircnc.gcode import parse_program

    machine = load_machine(machine_name)
    program = parse_program(Path(__file__).parent / "data" / data_file, machine)
    opts = PlanOptions.for_machine(machine, **options)
    return plan_program(program, machine, opts), program, machine, opts


@pytest.mark.parametrize("pole_turns", [False, True])
def test_a_seam_where_c_had_to_change_solution_plans_with_small_windows(pole_turns):
    """tests/data/head-bc-branch-seam.nc with 3-move windows: the committed motion of a window
    ended where C (limited to +-360 deg) could not continue on its solution, which was the
    one-line error "joint C cannot continue the last planning window's motion" without the turns
    at rest on pole waypoints. The bridge across the pole had wound C towards its limit (one
    quintic continuing a fast exit across a long run); with the edges brought to rest within 45
    deg it plans, every sample within the joint limits and tolerances (brute force)."""
    result, program, machine, options = _plan_data("head-bc", "head-bc-branch-seam.nc", tolerance_mode="corner",
                                                   window=3, pole_turns=pole_turns)
    assert_within_bounds(result.trajectory, program, machine, options)


def test_a_window_whose_seam_the_next_cannot_continue_is_planned_again_longer():
    """tests/data/mixed-bc-seam-continue.nc (a random program the fuzz found): with 3-move
    windows the committed motion of the first window ends where X cannot continue within its
    velocity limit, and no repair of the second window helps (the one-line error "joint X cannot
    continue the last planning window's motion" before). The engine holds each window's block
    until the next one plans, so it plans that window again, ending a window further on: every
    sample within the limits and tolerances (brute force), in fewer windows than the moves allow."""
    result, program, machine, options = _plan_data("mixed-bc", "mixed-bc-seam-continue.nc", tolerance_mode="corner",
                                                   window=3)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    assert np.all(np.diff(traj.t) > 0) and np.allclose(np.diff(traj.t), 1.0 / options.servo_rate)
    np.testing.assert_allclose(traj.tip[-1], program.tip[-1], atol=1e-9)
    assert len(result.plan.pulse) == program.move_count


def test_seams_beside_the_pole_continue_the_emitted_motion():
    """tests/data/trunnion-ac-seam-near-pole.nc (a random program the fuzz found), 3-move windows
    in contour mode: the seams fall where the free axis is bridged. A window re-measuring a
    stretch at its start solved the emitted ticks again, so it measured a motion that was not the
    one emitted: the output jumped at a seam (jerk 1,650 times Y's limit). Every sample of the
    whole output is within the limits and tolerances (brute force, across the seams)."""
    result, program, machine, options = _plan_data("trunnion-ac", "trunnion-ac-seam-near-pole.nc",
                                                   tolerance_mode="contour", window=3)
    assert result.windows > 2
    assert_within_bounds(result.trajectory, program, machine, options)


def test_a_window_measures_its_first_samples_against_the_move_before_it():
    """tests/data/head-bc-lead-segment.nc (a random constant-axis program shrunk by delta
    debugging), 3-move windows in contour mode: short moves blended over many ticks, so a sample
    just after a seam lies nearest a move that is already complete and not in the next window's
    moves. That window measured it against its own first move only (0.0522 mm against 0.05),
    could not repair a committed corner, and gave up: "did not meet the tolerances and limits in
    60 passes". Each window now measures against the move before its first as well."""
    result, program, machine, options = _plan_data("head-bc", "head-bc-lead-segment.nc",
                                                   tolerance_mode="contour", window=3)
    assert result.windows >= 3
    assert_within_bounds(result.trajectory, program, machine, options)


def test_exact_stop_scaling_converges_where_a_move_answers_its_slow_downs_weakly():
    """tests/data/mixed-bc-weak-exact-stop.nc (a random program the fuzz found), 10-move windows:
    a move whose exact-stop ratio fell by only 0.05 % for each 0.25 % slow-down crept towards its
    limit and the feed scaling gave up after 80 steps ("did not converge"). After 10 steps such a
    move takes the step its measured exponent asks for: the program plans, every sample within
    the limits and tolerances (brute force)."""
    result, program, machine, options = _plan_data("mixed-bc", "mixed-bc-weak-exact-stop.nc",
                                                   tolerance_mode="contour", window=10)
    assert_within_bounds(result.trajectory, program, machine, options)


def test_a_move_measured_alone_is_at_rest_on_both_sides():
    """tests/data/nutating-45-violent-neighbour.nc (the property test's random program): a 0.01 mm
    move turning the tool 0.3 rad, then a 37 mm move to the vertical. Measured alone in the
    exact-stop feed scaling, the long move's stretch began with the short one's last ticks, so
    the short move's jerk was counted for it: it was slowed 8x a step with the short one, to
    512x, until the window was too long to sample ("the joint limits would need the feed cut to
    0.2 % of programmed"). Alone, its ratios do not depend on its neighbour's feed (the stretch
    holds the end points on both sides), and the program plans within every bound."""
    from fircnc.fir import FirChain
    from fircnc.kinematics import inverse_kinematics
    from fircnc.feed_scaling import sampled_rest_to_rest_ratios
    from fircnc.planner import programmed_pulses, waypoints_pq
    from fircnc.trajectory import Plan, layout

    machine = load_machine("nutating-45")
    program = parse_program(Path(__file__).parent / "data" / "nutating-45-violent-neighbour.nc", machine)
    options = PlanOptions.for_machine(machine)
    way = waypoints_pq(program, options.tool_offset)
    fir = FirChain(options.fir_delays)
    joints = inverse_kinematics(machine, program.tip, program.axis)
    alone = []
    for neighbour in (1.0, 675.0):  # the short move at its programmed feed, then slowed to its limits
        scale = np.ones(program.move_count)
        scale[1] = neighbour
        pulse = programmed_pulses(program, machine, way) * scale
        plan = Plan(way, layout(pulse, np.zeros(len(pulse) - 1), program.dwell, np.full(len(pulse), fir.total_delay)),
                    pulse, np.zeros(len(pulse) - 1), fir, options.tool_offset, program.move_lines, program.feed)
        alone.append(sampled_rest_to_rest_ratios(plan, np.array([2]), machine, options.servo_rate, 0.005,
                                                 joints[[2]])[0][0])
    np.testing.assert_allclose(alone[0], alone[1], rtol=1e-3)  # (the ticks fall differently on it)
    assert alone[0].max() < 1.0  # the long move needs no slow-down of its own
    result, program, machine, options = _plan_data("nutating-45", "nutating-45-violent-neighbour.nc")
    assert_within_bounds(result.trajectory, program, machine, options)


def test_a_seam_sample_over_a_limit_under_committed_moves_only_is_a_clear_error():
    """Where the seam is already an exact stop and a sample over a limit has only committed moves
    under way, no repair of the new window helps: one line naming the joint, the quantity and
    how far over, not 60 passes. Samples over a limit elsewhere (a new move under way) are left
    to the repair."""
    from fircnc.errors import FircncError
    from fircnc.gcode import parse_program
    from fircnc.planner import StuckSeam, _raise_at_a_stuck_seam

    assert issubclass(StuckSeam, FircncError)  # where no window can be planned again: one line, exit 2

    machine = load_machine("head-bc")
    program = parse_program(Path(__file__).parent / "data" / "head-bc-branch-seam.nc", machine)
    ratios = np.full((6, 3, 5), 0.5)
    committed_only = np.array([True, True, True, False, False, False])
    ratios[4, 2, 0] = 3.0  # X's jerk over, but a new move is under way there
    _raise_at_a_stuck_seam(ratios, committed_only, program, machine, 7)  # nothing raised
    ratios[1, 1, machine.joint_names.index("C")] = 1.7  # C's acceleration over where only committed moves run
    with pytest.raises(FircncError, match=r"joint C cannot continue the last planning window's motion "
                                          r"within its limits \(acceleration x1\.7; try a larger --window\)"):
        _raise_at_a_stuck_seam(ratios, committed_only, program, machine, 7)


def test_move_limit_ratios_equal_a_brute_force_scan():
    """Each move's worst ratios over the samples where it is under way (a sample with none under
    way counting for the next move), against a loop over every (sample, move) pair; ranges of
    moves under way non-decreasing over the samples, as active_range gives them."""
    from fircnc.feed_scaling import move_limit_ratios

    rng = np.random.default_rng(7)
    for _ in range(100):
        n, moves = int(rng.integers(1, 200)), int(rng.integers(1, 15))
        first = np.sort(rng.integers(0, moves + 1, n))
        stop = np.minimum(np.maximum.accumulate(first + rng.integers(0, 5, n)), moves + 2)  # as active_range
        ratios = rng.random((n, 3, 4))
        expected = np.zeros((moves, 3))
        for i in range(n):
            for move in range(first[i], min(max(stop[i], first[i] + 1), moves)):
                expected[move] = np.maximum(expected[move], ratios[i].max(axis=1))
        np.testing.assert_array_equal(move_limit_ratios(ratios, first, stop, moves), expected)
        # the same from each sample's worst joint (N, 3)
        np.testing.assert_array_equal(move_limit_ratios(ratios.max(axis=2), first, stop, moves), expected)


def test_a_blend_out_of_tolerance_shrinks_its_sharp_corner_not_the_arc_beside_it():
    """samples/arcs-pocket.nc: where a line turns 90 degrees into an arc of 0.18 mm chords, the
    first pass in contour mode is out of tolerance there. Shrinking every corner under way
    (sixty chords' full overlaps) made contour mode 17 % slower than corner mode (8.09 against
    6.92 s); the early passes now shrink only the corners turning at least half as much as the
    sharpest one near the sample, and contour mode, the looser of the two, is the faster."""
    from conftest import SAMPLES
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-ac")
    cycles = {mode: interpolate(SAMPLES / "arcs-pocket.nc", machine, tolerance_mode=mode).result.plan.duration
              for mode in ("corner", "contour")}
    assert cycles["contour"] < cycles["corner"]


@pytest.mark.parametrize("name, tolerance", [("arcs-pocket", 0.01), ("swarf-ruled", 0.002)])
def test_contour_mode_at_a_tight_tolerance_is_no_slower_than_corner_mode(name, tolerance):
    """Contour mode measures the looser error (the path, not the corner point), so with the same
    repair it should not be slower. samples/arcs-pocket.nc at 0.01 mm: a sample at the end of an
    arc of 0.2 mm chords lies near a 90 deg corner whose overlap the early passes had shortened
    to a few ms, and they went on shortening it, 1 ms a pass, while the chords beside it held the
    error (21x, then 1.2x the tolerance) for 25 passes: 19.39 s against corner mode's 16.31 s (a
    corner blended over under a tenth of its filter delay no longer counts as the sharp one).
    samples/swarf-ruled.nc at 0.002 mm: the first pass slowed the curve's moves and shortened its
    corners at once, 5.2x over the tolerance then 0.78x: 18.59 s against 15.07 s (a corner
    between two moves slowed for the curve is now repaired by that alone). Within 2 % of corner
    mode, every sample within bounds (brute force)."""
    from conftest import SAMPLES, assert_within_bounds
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-ac")
    runs = {mode: interpolate(SAMPLES / f"{name}.nc", machine, tolerance_mode=mode, position_tolerance=tolerance)
            for mode in ("corner", "contour")}
    cycles = {mode: run.result.plan.duration for mode, run in runs.items()}
    assert cycles["contour"] <= 1.02 * cycles["corner"], cycles
    contour = runs["contour"]
    assert_within_bounds(contour.trajectory, contour.program, machine, contour.options)


def _planned_blocks(path, machine, **options):
    from fircnc.gcode import parse_program

    opts = PlanOptions.for_machine(machine, **options)
    return list(stream_plan([parse_program(path, machine)], machine, opts)), opts


def _assert_within_bounds(blocks, path, machine, opts):
    """Every sample of ``blocks`` within the tolerances and joint limits, by brute force."""
    from types import SimpleNamespace

    from fircnc.gcode import parse_program

    traj = SimpleNamespace(**{key: np.concatenate([getattr(b, key) for b in blocks]) for key in ("tip", "axis", "joints")})
    assert_within_bounds(traj, parse_program(path, machine), machine, opts)


def test_windows_of_long_slow_moves_hold_a_bounded_number_of_samples(tmp_path, ac_machine, monkeypatch):
    """A window's samples are held while it is planned, and 400 moves of 300 mm at F100 would be
    72,000 s of motion (about 60 GB). Moves whose programmed motion would last over
    window_samples ticks go to the next window: here 18 s moves and a 20,000-tick budget, one
    move a window, each block within the budget, every sample within bounds, and the cycle
    that of one window of all within 0.1 % (that one stops at the reversals on the moves' own
    filters, which a window of one move cannot choose for its last corner)."""
    text = "G90 G94 G21\nG0 X0 Y0 Z0 A0 C0\n" + "".join(
        f"G1 X{30 if k % 2 == 0 else 0} Y{2.0 * (k + 1)} Z0 F100\n" for k in range(6))
    import fircnc.engine

    path = write_program(tmp_path, text)
    tries = []
    plan_window = fircnc.engine.plan_window
    monkeypatch.setattr(fircnc.engine, "plan_window", lambda *a, **k: tries.append(1) or plan_window(*a, **k))
    small, opts = _planned_blocks(path, ac_machine, window_samples=20_000)
    assert len(tries) == len(small)  # the programmed feeds told the engine: no window planned twice
    whole, _ = _planned_blocks(path, ac_machine, window_samples=10_000_000)
    assert len(whole) == 1 and len(small) == 6
    assert max(len(b.t) for b in small) <= opts.window_samples
    _assert_within_bounds(small, path, ac_machine, opts)
    assert abs(small[-1].end[-1] - whole[0].end[-1]) <= 1e-3 * whole[0].end[-1]


def test_a_window_slowed_by_the_limits_beyond_its_sample_budget_is_planned_again_smaller(tmp_path, ac_machine):
    """Rotary moves at F5000 (clear of the pole): programmed, ten of them last under 2 s, but the
    A and C limits slow them to 4.4 s, so a window of all ten would hold 4,400 samples. With a 3,000-tick
    budget the planner finds that before sampling and the window is planned again with the moves
    that fit; every sample still within tolerance and limits (brute force)."""
    text = "G90 G94 G21\nG0 X0 Y0 Z0 A0 C0\n" + "".join(
        f"G1 X{2 * k + 2} Y0 Z0 A{60 if k % 2 == 0 else 20} C{30 * k} F5000\n" for k in range(10))
    path = write_program(tmp_path, text)
    blocks, opts = _planned_blocks(path, ac_machine, window_samples=3000)
    assert len(blocks) > 1
    assert max(len(b.t) for b in blocks) <= opts.window_samples
    _assert_within_bounds(blocks, path, ac_machine, opts)


def test_seams_of_a_program_whose_tool_axis_stays_inside_the_cone_continue():
    """tests/data/nutating-45-in-cone-seams.nc (found by a fuzz): the tool axis stays 4 mrad from
    vertical, inside the singular cone (5 mrad) of nutating-45, for the whole program. The first
    window, wholly inside the cone, kept the exact solution's B with C held, 0.0078 rad off the
    wanted axis; the next, continuing its samples, bridged them and set B nearest (0.0106 rad
    away): a jump at every seam ("joint X cannot continue the last planning window's motion",
    jerk x54,000) with 3- and 10-move windows. Now every window sets B as a bridge would: every
    sample within the limits and tolerances (brute force), the axis 0.0028 rad off at most."""
    for window in (3, 10):
        result, program, machine, options = _plan_data("nutating-45", "nutating-45-in-cone-seams.nc",
                                                       tolerance_mode="contour", window=window)
        assert result.windows > 2
        assert_within_bounds(result.trajectory, program, machine, options)
        assert result.axis_error.max() < 0.004


def test_a_move_longer_than_the_window_budget_is_planned_in_pieces_as_one(tmp_path):
    """A 100 mm move at F60 (100 s) with a window budget of 10 s (8 budgets: it was refused, "too
    long to sample in one window: split it"): cut into pieces along P and Q, blended over the
    whole filter delay, it runs as the one move: cycle L / F + Td, and between the ramps the tip
    at X0 + F (t - Td / 2) (a box of width T delays by T / 2), ending exactly on the end point."""
    from fircnc.engine import plan_program, split_long_moves
    from fircnc.gcode import parse_program

    machine = load_machine("trunnion-ac")
    options = PlanOptions.for_machine(machine, window_samples=10000)
    path = write_program(tmp_path, "G21 G90 G94\nG0 X-50 Y0 Z0\nG1 X50 F60\nG1 X51 Y1 F600\n")
    program = parse_program(path, machine)
    pieces = split_long_moves(program, machine, options)
    assert pieces.move_count == 1 + int(np.ceil((100.0 + 0.16) / 10.0)) and np.all(pieces.lines[1:-1] == 3)
    assert np.allclose(pieces.tip[1:-1, 1:], 0.0) and np.all(np.diff(pieces.tip[:-1, 0]) > 0)
    assert np.array_equal(pieces.tip[[0, -2, -1]], program.tip) and np.all(pieces.feed[:-1] == 1.0)
    assert split_long_moves(program, machine, PlanOptions.for_machine(machine)) is program
    result = plan_program(program, machine, options)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    td = 0.16
    long_end = float(result.plan.start[len(pieces.tip) - 3] + result.plan.pulse[len(pieces.tip) - 3])
    assert long_end == pytest.approx(100.0, abs=1e-9)  # the pieces' pulses run on as one pulse of 100 s
    mid = (traj.t > td) & (traj.t < 100.0)
    np.testing.assert_allclose(traj.tip[mid, 0], -50.0 + 1.0 * (traj.t[mid] - td / 2), rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj.tip[-1], program.tip[-1], atol=1e-12)


def test_a_plan_too_long_to_sample_is_refused_when_resampled_too(tmp_path):
    """A measured pass that re-samples only around its changes (the previous pass given) refuses
    a plan too long to sample as the whole-plan sampling does, with a one-line error naming the
    program line: a random nutating-45 program's blending once scaled a feed 10^10 x and asked
    numpy for 44 trillion ticks (MemoryError)."""
    from fircnc.errors import FircncError
    from fircnc.fir import FirChain
    from fircnc.planner import PlanOptions, programmed_pulses, waypoints_pq, window_cone
    from fircnc.window import Window

    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 F1200\nX10\nX10 Y10\nX20 Y10\n"),
                            machine)
    options = PlanOptions.for_machine(machine)
    way = waypoints_pq(program, options.tool_offset)
    win = Window(program, machine, options, FirChain(options.fir_delays), way,
                 programmed_pulses(program, machine, way), None, np.ones(3, dtype=bool),
                 window_cone(program, options), shrinkable=False)
    scale = np.ones(3)
    plan = win.make_plan(win.pulses(scale), np.zeros(2), 0.0)
    first = win.measure(plan, scale, 0, None, None)
    slow = np.array([1.0, 1e10, 1.0])
    long_plan = win.make_plan(win.pulses(slow), np.zeros(2), 0.0, plan)
    with pytest.raises(FircncError) as raised:
        win.measure(long_plan, slow, 0, None, None, first)
    assert raised.value.line == 4 and "feed cut" in str(raised.value)  # the slowed move, X10 Y10


@pytest.mark.parametrize("window", [3, 10])
def test_the_start_branch_is_chosen_along_the_moves_not_at_the_waypoints_alone(tmp_path, window):
    """trunnion-ac: 200 moves with the tool tilted 7 deg on A's negative side, then a move whose
    axis passes 2-3 deg beside the pole to 10 deg on the other side, then 31 deg there, past A's
    -30 deg end on the negative solution. The waypoints alone change solution at that move (the
    nearest step), so the first window started on A-, but the samples keep their solution beside
    the pole: a later window could not continue ("joint X cannot continue", old code, windows of
    3 and 10). The start is now chosen along the moves; every window plans, within bounds, as
    long as one window of the whole program."""
    machine = load_machine("trunnion-ac")
    lines = ["G21 G90 G94", "G1 X0 Y0 Z0 I-0.041088 J-0.120037 K0.991919 F1500"]
    lines += [f"X{0.5 * i:.3f} Y{0.3 * (i % 2):.3f}" for i in range(1, 201)]
    lines += ["X105 Y5 I0.184263 J-0.014128 K0.982775", "X110 Y5 I0.499296 J0.131726 K0.856359"]
    program = parse_program(write_program(tmp_path, "\n".join(lines) + "\n"), machine)
    options = PlanOptions.for_machine(machine, window=window)
    from fircnc.engine import plan_program
    whole = plan_program(program, machine, PlanOptions.for_machine(machine, window=400))
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)
    assert result.trajectory.joints[:, machine.index("A")].min() > -1e-9  # on A's positive solution all along
    assert result.plan.duration == pytest.approx(whole.plan.duration, rel=0.01)


def test_the_start_branch_is_chosen_finely_where_the_moves_pass_near_the_pole():
    """A random program (fuzz): the tool axis at 13 deg turns sharply 3.6 deg beside the pole and
    later tilts 49 deg, where only A's positive solution reaches. At 16 points a move the start's
    choice stepped to the other solution beside the pole (the free axis turned over 90 deg between
    two points) and started the first of its 10-move windows on A-, which a later one could not
    continue ("joint C cannot continue"); the points are now spaced by half the distance to the
    pole. It plans within bounds, on A+ from the start."""
    machine = load_machine("trunnion-ac")
    program = parse_program(Path(__file__).parent / "data" / "trunnion-ac-pole-pass-branch.nc", machine)
    options = PlanOptions.for_machine(machine, window=10, position_tolerance=0.3, orientation_tolerance=0.002)
    from fircnc.engine import plan_program
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)
    assert result.trajectory.joints[:, machine.index("A")].min() > -1e-9


def test_a_program_in_angles_starts_on_its_programmed_solution_through_the_pole():
    """A random posted program in angles (fuzz): its chords follow the joint path from A -20.5
    through A 0 (the pole) to A 101 deg. The start's solution is chosen on its waypoints, which
    follow that path; along the tool path sampled finely (as for tool vectors), the pass 0.15 deg
    beside the pole kept its solution, and the start was put on A +14.4, C +180 deg (nearest in
    range for that path), which the programmed crossing then took past A's -30 deg end at a seam
    of its 3-move windows ("joint C cannot continue"). It plans within bounds from the
    programmed A -14.4 deg."""
    from fircnc.engine import plan_program

    machine = load_machine("trunnion-ac")
    program = parse_program(Path(__file__).parent / "data" / "trunnion-ac-angles-through-pole.nc", machine)
    options = PlanOptions.for_machine(machine, window=3)
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)
    assert np.degrees(result.trajectory.joints[0, machine.index("A")]) == pytest.approx(-14.392, abs=1e-6)


def test_a_window_whose_repair_fails_after_a_seam_is_planned_again_from_the_window_before():
    """A random program (fuzz) on head-bc with the tool 1-3 deg from vertical, dwells and stops:
    in 10-move windows the bridge continuing a seam turned C at a stop 1.4 cones from the pole,
    the tool axis 1.39x its tolerance off, which no shorter blend or lower feed repairs ("did not
    meet the tolerances and limits in 60 passes"). A repair that fails after a seam now plans the
    window before again, longer, as a stuck seam does; the program plans within bounds."""
    from fircnc.engine import plan_program

    machine = load_machine("head-bc")
    program = parse_program(Path(__file__).parent / "data" / "head-bc-near-pole-dwells.nc", machine)
    options = PlanOptions.for_machine(machine, window=10, position_tolerance=0.3, orientation_tolerance=0.03)
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)


def test_nearest_beside_picks_the_nearest_of_the_others_on_each_side():
    """_nearest_beside against a brute-force scan: for each marked move, the nearest move of the
    other mask before it and after it (or on it)."""
    from fircnc.planner import _nearest_beside

    rng = np.random.default_rng(4)
    for _ in range(200):
        k = int(rng.integers(1, 40))
        moves, among = rng.random(k) < 0.2, rng.random(k) < rng.choice([0.0, 0.1, 0.5])
        want = np.zeros(k, dtype=bool)
        candidates = np.flatnonzero(among)
        for i in np.flatnonzero(moves):
            if not len(candidates):
                break
            after, before = candidates[candidates >= i], candidates[candidates < i]
            want[after[0] if len(after) else candidates[-1]] = True
            want[before[-1] if len(before) else candidates[0]] = True
        assert np.array_equal(_nearest_beside(moves, among), want)


def test_a_speed_up_out_of_tolerance_beside_it_sends_back_only_its_nearest(tmp_path, monkeypatch):
    """A speed-up trial that puts a move out of tolerance that was not sped up (the tool axis of a
    free axis bridged across several moves beside the pole) sends back the sped-up moves nearest
    it and tries again, where it used to send every move half-way back: a 300-move wavy raster
    on nutating-45 plans over 10 % faster than with the old rule (0.83x when this was written),
    within bounds by brute force both ways."""
    import fircnc.planner as planner
    from fircnc.engine import plan_program
    from fircnc.programs import moves_to_gcode, wavy_raster

    machine = load_machine("nutating-45")
    tip, axis = wavy_raster(300, step=0.5)
    program = parse_program(write_program(tmp_path, "\n".join(moves_to_gcode(tip, axis, 1800)) + "\n"), machine)
    options = PlanOptions.for_machine(machine)
    now = plan_program(program, machine, options)
    monkeypatch.setattr(planner, "_nearest_beside", lambda moves, among: np.zeros(len(among), dtype=bool))
    before = plan_program(program, machine, options)
    assert now.plan.duration < 0.9 * before.plan.duration
    for result in (now, before):
        assert_within_bounds(result.trajectory, program, machine, options)


@pytest.mark.parametrize("window", [3, 5, 400])
def test_a_pole_passage_turns_the_free_axis_the_way_its_range_needs_later_on(window):
    """head-bc with C limited to +-200 deg (B > 0: C is the tilt's azimuth): a sweep of the tilt's
    azimuth from -60 to 190 deg (only B > 0 keeps C in range), up through the vertical and down
    towards azimuth 10, then on to 60. Straight through the pole (C held, B changing sign) the last
    sweep takes C to 240 deg: a window that passes the pole alone chose that (in range for its own
    samples), and the next could only jump from it ("joint C cannot continue the last planning
    window's motion", jerk x1.2e7, before); planned whole, it was a range error. C must turn by
    -180 deg at the pole: the engine gives a window that passes a singularity the path after it
    where that changes the solution it ends on (branch_lookahead), the turn is taken at rest on
    the pole waypoint (pole_turns, on the waypoints' joints solved along all the moves), and the
    motion ends at C 60, B 30 deg (analytic), every sample within the limits and tolerances
    (brute force) and C within its range."""
    import copy

    from conftest import machine_dict
    from fircnc.engine import plan_program
    from fircnc.machine import machine_from_dict

    data = copy.deepcopy(machine_dict("head-bc"))
    data["joints"]["C"].update(min=-200, max=200)
    machine = machine_from_dict(data, where="head-bc-c200")
    tilts = [(30, -60 + 25 * k) for k in range(11)] + [(15, 190), (0, 190), (15, 10), (30, 10)] \
        + [(30, 10 + 10 * k) for k in range(1, 6)]
    lines = ["G21 G90 G94"]
    for n, (theta, phi) in enumerate(tilts):
        t, p = np.radians(theta), np.radians(phi)
        lines.append(f"G1 X{5 * n} Y0 Z0 I{np.sin(t) * np.cos(p):.6f} J{np.sin(t) * np.sin(p):.6f} "
                     f"K{np.cos(t):.6f} F1000")
    program = parse_program("pole-sweep.nc", machine, enumerate(lines + ["M30"], start=1))
    options = PlanOptions.for_machine(machine, tolerance_mode="corner", window=window)
    result = plan_program(program, machine, options)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    c, b = machine.joint_names.index("C"), machine.joint_names.index("B")
    assert np.all(np.abs(np.degrees(traj.joints[:, c])) <= 200.0 + 1e-9)
    np.testing.assert_allclose(np.degrees(traj.joints[[0, -1]][:, [c, b]]), [[-60.0, 30.0], [60.0, 30.0]], atol=1e-3)  # (I J K to 6 places)


def test_a_window_whose_repair_does_not_converge_stops_at_its_corners_instead():
    """A head (C carrying A, pivot 120 mm) on a chain of three filters (50, 30, 10 ms) at 2 kHz,
    one G83 peck cycle: the tiny clearance move before the peck has the jerk its filters give it
    whatever its feed (its pulse, under a millisecond, is far shorter than the shortest filter), so
    the blend beside it stayed 0.2-4 % over Z's jerk limit while the repair slowed the next move
    in vain: "the planner did not meet the tolerances and limits in 60 passes" (a random
    program the fuzz found, reduced). Where the repair does not converge, the window stops at
    every new corner on its rest-to-rest feeds, which the feed scaling measured feasible: every
    sample within the limits and tolerances (brute force), the hole reached."""
    from fircnc.engine import plan_program
    from fircnc.machine import machine_from_dict

    linear = {"velocity": 250, "acceleration": 4000, "jerk": 80000, "min": -2000, "max": 2000}
    machine = machine_from_dict({
        "name": "head-ac-3-filters",
        "chains": {"tool": [{"joint": "X", "type": "linear", "axis": [1, 0, 0]},
                            {"joint": "Y", "type": "linear", "axis": [0, 1, 0]},
                            {"joint": "Z", "type": "linear", "axis": [0, 0, 1]},
                            {"joint": "C", "type": "rotary", "axis": [0, 0, 1], "origin": [0, 0, 0]},
                            {"joint": "A", "type": "rotary", "axis": [1, 0, 0], "origin": [0, 0, 120]}],
                   "workpiece": []},
        "tool_axis": [0, 0, 1],
        "joints": {"X": linear, "Y": linear,
                   "Z": {"velocity": 150, "acceleration": 3000, "jerk": 60000, "min": -800, "max": 400},
                   "C": {"velocity": 150, "acceleration": 1500, "jerk": 30000, "min": -270, "max": 270},
                   "A": {"velocity": 100, "acceleration": 1000, "jerk": 20000, "min": -110, "max": 110}},
        "controller": {"servo_rate": 2000, "fir": [0.05, 0.03, 0.01],
                       "tolerance": {"position": 0.02, "orientation": 0.01}, "tool_offset": 20.0}},
        where="head-ac-3-filters")
    lines = ["G21 G90 G94 G17", "G0 X0 Y0 Z25.052 I0 J0 K1",
             "G99 G83 X-5.014 Y7.462 Z18.108 R21.052 Q1.14 P0.02 F300", "G80", "G0 Z30", "M30"]
    program = parse_program("peck.nc", machine, enumerate(lines, start=1))
    options = PlanOptions.for_machine(machine, tolerance_mode="corner")
    result = plan_program(program, machine, options)
    assert_within_bounds(result.trajectory, program, machine, options)
    assert result.trajectory.tip[:, 2].min() == pytest.approx(18.108, abs=1e-6)  # the hole's depth


def test_a_feed_scaling_that_does_not_converge_names_the_line_of_its_slowest_move(tmp_path, monkeypatch):
    """The exact-stop feed scaling's give-up (after FEED_STEPS steps; here 1, so the paper's
    example gives up with both moves over their limits) is a one-line error naming the line of
    the move furthest over its limits, exit code 2, no traceback."""
    from click.testing import CliRunner

    import fircnc.exact_stop as exact_stop
    from fircnc.cli import main

    monkeypatch.setattr(exact_stop, "FEED_STEPS", 1)
    program = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 I0 J0 K1 F1800\nX10 I0.2 J0 K0.98\n"
                                      "X10 Y10 I0 J0.3 K0.954\nM30\n")
    result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(tmp_path / "o.csv")])
    assert result.exit_code == 2 and not (tmp_path / "o.csv").exists()
    message = result.output.strip()
    assert len(message.splitlines()) == 1 and "Traceback" not in result.output
    assert re.match(rf"{re.escape(str(program))}:[34]: feed scaling to the joint limits did not converge in 1 steps "
                    r"\(this move last at [0-9.e+]+ of its limits", message), message
