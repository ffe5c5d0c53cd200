"""Unwinding a limited rotary axis at a rapid (G0) in a program of tool vectors. No I/O.

The planner runs every move the short way round, as it interpolates the tool vectors, so a
program whose tool azimuth keeps turning one way (passes round a boss, a spiral of cuts) winds
a rotary axis on and on: head-bc's C, +-360 deg, leaves its range after two turns. While the
tool cuts, nothing else follows the path. Between cuts, on a rapid, the tool may take the long
way, as a post unwinds an axis with cables at a retract.

So the motion is followed along the moves (:func:`~fircnc.kinematics.along_moves`) as the
planner solves it (either branch, ranges first; a piece of a program from the joints where the
piece before ended). Only where a limited axis whose range spans a whole turn or more then
leaves its range, the program is cut into blocks of moves at its runs of rapids (between two
feed moves), and each block is shifted by the fewest whole turns from the block before that
keep it in range (the axis followed without its range, which must not pick the branch). Where
the shift changes, the tool turns in place by those turns at the end of the run's first rapid
whose tool axis is clear of the singularity (in a post's order, the top of the retract; beside
a singularity, turning the free axis hardly moves the tool axis, so the planner would not see
it): rapids with the tip held, laid out as chords along the joint path
(:func:`~fircnc.rotary_chords.rotary_path`, as for a rapid in rotary angles), back to the same pose.
Where every rapid of the run is on or beside the singularity (a vertical retract on a B/C head)
and the turn is of the axis free there, it is taken at the end of the run's first rapid tilted
off the singularity: the other axis tilts the tool by ``UNWIND_CLEARANCE``, the free axis turns,
the tilt goes back. Where a block alone spans more than the range, or the turn is of another
axis with no rapid clear of the singularity, the program stays as it is, and the planner names
the line where the axis leaves its range.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fircnc.gcode import Program, with_moves
from fircnc.kinematics import (HISTORY_JUMP, TWO_PI, UnreachableError, along_moves, forward_kinematics,
                               inverse_kinematics, singular_distance, singular_tool_axis, turns_into_range)
from fircnc.machine import Machine
from fircnc.rotary_chords import RANGE_ROUNDING, ROTARY_RAPID_CHORD_TOLERANCE, rotary_path
from fircnc.rows import true_runs

UNWIND_CLEARANCE = 0.1  # rad: the least distance from the singularity of a tool axis turned in place
UNWOUND = "unwinds of a limited rotary axis turned in place at a rapid (G0)"
_WIDE = 1e9  # rad: the range of an axis to unwind while the motion is followed and a turn laid out


def unwind_at_rapids(program: Program, machine: Machine, start: np.ndarray | None = None
                     ) -> tuple[Program, np.ndarray | None]:
    """``program`` with its limited rotary axes unwound at rapids where the motion would wind
    them past their ranges (module docstring), and the joints (mm, rad) where it then ends (None
    where a tool axis is out of reach).

    ``start``: the joints where the piece before ended (the motion continues from them); None
    at a program's start, whose turns are then chosen for the fewest turns in place. Counted in
    ``counts`` (:data:`UNWOUND`)."""
    low, high = machine.ranges()
    limited = windable_axes(machine)
    if not limited:
        return program, None
    if program.move_count == 0:
        return program, start
    wide = replace(machine, limits=tuple(replace(lim, minimum=-_WIDE, maximum=_WIDE) if c in limited else lim
                                         for c, lim in enumerate(machine.limits)))
    try:  # (along the moves: the waypoints alone may step round the singularity the other way)
        tip, axis, at_waypoint = along_moves(machine, program.tip, program.axis)
        # as the planner solves it (either branch, either way past a pole, in range first): in
        # range, and going on from the last piece without a jump, nothing to unwind
        joints = inverse_kinematics(machine, tip, axis, history=None if start is None else start[None, :])
        rotary = machine.rotary_mask
        if _inside(machine, joints, limited) and (start is None or len(joints) < 2 or np.abs(
                joints[1, rotary] - joints[0, rotary]).sum() <= HISTORY_JUMP):
            return program, joints[-1]
        # how far the motion winds the axes to unwind, without their ranges, which must not pick
        # the branch (after a history, a change of solution where a whole turn would do); a piece
        # goes on from the joints where the last one left it
        joints = inverse_kinematics(wide, tip, axis, history=None if start is None else start[None, :])
    except UnreachableError:
        return program, None  # the planner names the line
    if _inside(machine, joints, limited):
        return program, joints[-1]
    blocks, turn_at, pole_at = _blocks(program, machine, continuing=start is not None)
    turns = np.zeros((len(blocks), len(joints[0])), dtype=int)
    for c in limited:
        spans = [joints[at_waypoint[first]:at_waypoint[stop] + 1, c] for first, stop in blocks]
        chosen = _block_turns([(v.min(), v.max()) for v in spans], low[c], high[c], start is None)
        if chosen is None:
            return program, joints[-1]  # a block past its range by itself, or from where the last piece left it
        turns[:, c] = chosen
    # the turns of each waypoint, after any turn in place there: its block's, in a run of rapids
    # the block before's up to the waypoint that turns
    shift = np.zeros((program.move_count + 1, len(joints[0])))
    turning = []
    for b, (first, stop) in enumerate(blocks):
        shift[first:] = turns[b] * TWO_PI
        if b and (turns[b] != turns[b - 1]).any():
            change = turns[b] - turns[b - 1]
            at, tilted = turn_at[b - 1], False
            if at is None:  # no rapid there clear of the singularity: a tilted turn at the retract's top
                at, tilted = pole_at[b - 1], _free_axis_turns(machine, change)
                if not tilted:
                    return program, joints[-1]
            turning.append((at, change, tilted))
            shift[blocks[b - 1][1]:at] = turns[b - 1] * TWO_PI
    point_move = np.clip(np.searchsorted(at_waypoint, np.arange(len(joints)), side="right") - 1, 0,
                         program.move_count)
    shifted = joints + shift[point_move]
    if not _inside(machine, shifted, limited):  # (a rapid between blocks past the range)
        return program, joints[-1]
    way = shifted[at_waypoint]
    if not turning:  # in range with the first block's turns throughout
        return program, way[-1]
    return _turned_in_place(program, wide, way, turning), way[-1]


def unwinds(program: Program, machine: Machine) -> bool:
    """Whether the planner unwinds ``program`` at its rapids: a program of tool vectors on a
    machine with an axis it may wind (:func:`windable_axes`); a program in rotary angles follows
    its own unwinds."""
    return program.start_joints is None and bool(windable_axes(machine))


def unwound(program: Program, machine: Machine) -> Program:
    """A whole program with the unwinds the planner gives it (:func:`unwind_at_rapids`, where it
    :func:`unwinds` it): what its output is measured against."""
    return unwind_at_rapids(program, machine)[0] if unwinds(program, machine) else program


def _block_turns(spans: list[tuple[float, float]], low: float, high: float, free_start: bool) -> list[int] | None:
    """Whole turns (one per block) that keep each block's span (min, max; rad) of an axis inside
    [low, high]: each the nearest to the block before's that fits; the first 0, or with
    ``free_start`` whichever fitting one leaves the fewest changes (then the smallest). None
    where a block fits no turn near."""
    def fitting(span: tuple[float, float], near: int) -> list[int]:
        return turns_into_range(span[0], span[1], low, high, near)

    best = None
    firsts = fitting(spans[0], 0)
    for first in (firsts if free_start else [k for k in firsts if k == 0]):
        turns = [first]
        for span in spans[1:]:
            fits = fitting(span, turns[-1])
            if not fits:
                break
            turns.append(fits[0])
        else:
            changes = sum(a != b for a, b in zip(turns, turns[1:]))
            if best is None or changes < best[0]:
                best = (changes, turns)
    return None if best is None else best[1]


def _inside(machine: Machine, joints: np.ndarray, limited: list[int]) -> bool:
    return bool((machine.past_range(joints[:, limited], limited) <= RANGE_ROUNDING).all())


def windable_axes(machine: Machine) -> list[int]:
    """The limited rotary axes whose range spans a whole turn or more: those a program may wind
    past their range, and that turn in place to the same pose."""
    low, high = machine.ranges()
    return [int(c) for c in np.flatnonzero(machine.rotary_mask)
            if (np.isfinite(low[c]) or np.isfinite(high[c])) and high[c] - low[c] >= TWO_PI]


def hold_from(program: Program) -> int | None:
    """The first move of the program's last run of rapids after a feed move, if a feed move follows
    it: a piece of a program read in pieces is unwound up to there, since the turn at that run
    depends on the block after it, which the next piece goes on with."""
    feed = np.flatnonzero(~program.rapid)
    runs = [(a, b) for a, b in true_runs(program.rapid) if len(feed) and feed[0] < a and b <= feed[-1]]
    return runs[-1][0] if runs else None


def _blocks(program: Program, machine: Machine, continuing: bool
            ) -> tuple[list[tuple[int, int]], list[int | None], list[int]]:
    """The program's blocks of moves [first, stop) between its runs of rapids (moves [a, b)
    between two feed moves, or from the start of a piece ``continuing`` the one before; a run
    ends the block before), and for each run the waypoint where an unwind turns in place: the
    end of its first rapid clear of the singularity by :data:`UNWIND_CLEARANCE` (in a post's
    order, the retract), None where none is; and the end of its first rapid (where a turn of the
    free axis on the singularity is tilted off it, :func:`_turned_in_place`)."""
    rapid = program.rapid
    feed = np.flatnonzero(~rapid)
    runs = [(a, b) for a, b in true_runs(rapid)
            if len(feed) and (feed[0] < a or (continuing and a == 0)) and b <= feed[-1]]
    clear = singular_distance(machine, program.axis) >= UNWIND_CLEARANCE
    turn_at = [next((w for w in range(a + 1, b + 1) if clear[w]), None) for a, b in runs]
    stops = [a for a, _ in runs] + [program.move_count]
    return list(zip([0] + [b for _, b in runs], stops)), turn_at, [a + 1 for a, _ in runs]


def _free_axis_turns(machine: Machine, change: np.ndarray) -> bool:
    """Whether the whole turns ``change`` (n_joints) are of the axis that turns freely at the
    singularity alone: a turn that a tilt off the singularity shows in the tool axis."""
    free = machine.index(singular_tool_axis(machine)[0])
    return bool(change[free] != 0 and np.count_nonzero(change) == 1)


def _tilted_turn(machine: Machine, after: np.ndarray, turns: np.ndarray, rotary: list[int]) -> list[np.ndarray]:
    """Joints (rad) along a turn by ``turns`` of the axis that is free at the singularity, ending
    at the rotary angles ``after`` (of the joints ``rotary``) on or near it: the other rotary
    axis tilts the tool by :data:`UNWIND_CLEARANCE` further off the singularity (the way that
    stays in its range), the free axis turns there, the tilt goes back. Turning on the
    singularity itself would not move the tool axis, so the planner, which follows the tool
    axis, would not see it."""
    low, high = machine.ranges()
    free = machine.index(singular_tool_axis(machine)[0])
    tilt = next(c for c in rotary if c != free)
    k = rotary.index(tilt)
    before = after - TWO_PI * turns[rotary]

    def away(sign: float) -> float:  # how far off the singularity the tilted tool axis lies
        q = np.zeros((1, len(machine.joints)))
        q[0, rotary] = before
        q[0, tilt] += sign * UNWIND_CLEARANCE
        inside = low[tilt] - RANGE_ROUNDING <= q[0, tilt] <= high[tilt] + RANGE_ROUNDING
        return float(singular_distance(machine, forward_kinematics(machine, q)[1])[0]) if inside else -1.0

    sign = max((1.0, -1.0), key=away)
    tilted_before, tilted_after = before.copy(), after.copy()
    tilted_before[k] += sign * UNWIND_CLEARANCE
    tilted_after[k] += sign * UNWIND_CLEARANCE
    legs = [(before, tilted_before), (tilted_before, tilted_after), (tilted_after, after)]
    return [q for a, b in legs for q in rotary_path(machine, a, b, rotary, ROTARY_RAPID_CHORD_TOLERANCE)]


def _turned_in_place(program: Program, machine: Machine, way: np.ndarray,
                     turning: list[tuple[int, np.ndarray, bool]]) -> Program:
    """``program`` with a turn in place at each waypoint w of ``turning`` by the whole turns
    given (n_joints each), tilted off the singularity where flagged (:func:`_tilted_turn`): the
    tool tip held at w while the rotary joints turn along their joint path to ``way[w]`` (mm,
    rad; the joints after the turn) from the same pose those turns back,
    as rapids of the line of the move that ends there, laid out as chords
    (:func:`~fircnc.rotary_chords.rotary_path`; ``machine`` with the turning axes' ranges wide, since
    ``way`` is on the branch followed, which need not be the planner's)."""
    rotary = list(np.flatnonzero(machine.rotary_mask))
    inserted = {}
    for w, turns, tilted in turning:
        ends = np.array(_tilted_turn(machine, way[w, rotary], turns, rotary) if tilted else
                        rotary_path(machine, way[w, rotary] - TWO_PI * turns[rotary], way[w, rotary], rotary,
                                    ROTARY_RAPID_CHORD_TOLERANCE))
        axes = forward_kinematics(machine, ends)[1]
        axes[-1] = program.axis[w]  # the same pose, exactly
        inserted[w] = axes
    # new moves: each move as it was, and after the move that ends at w, those turning in place
    count = np.ones(program.move_count, dtype=int)
    for w, axes in inserted.items():
        count[w - 1] += len(axes)
    move = np.repeat(np.arange(program.move_count), count)
    turned = np.arange(len(move)) != (np.cumsum(count) - count)[move]  # not the first of its group
    ends = move + 1  # each new move's end waypoint, as programmed
    tip = np.vstack([program.tip[:1], program.tip[ends]])
    axis = np.vstack([program.axis[:1], program.axis[ends]])
    axis[1:][turned] = np.concatenate([inserted[w] for w in sorted(inserted)])
    # (a stop or dwell before the turn)
    return with_moves(program, move, tip, axis, ~turned, np.where(turned, np.nan, program.duration[move]),
                      program.rapid[move] | turned, (UNWOUND, len(turning)))
