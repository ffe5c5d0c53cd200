"""Merging runs of collinear moves into one move: a short-segment program planned by design. No I/O.

CAM output often puts a waypoint every 0.1-0.5 mm along straight lines (a point spacing, not
a corner). Each is a corner to the planner, whose feed scaling and repair then act on dozens of
tiny moves under way at once: a 3+2 zigzag of 30 mm rows in 0.1 mm moves took a 181.7 s cycle
on trunnion-ac, the same rows as one move each 66.4 s. Where consecutive moves lie on one straight
line with one tool axis, at the same feed and tolerances and with no stop between them, one
move runs them: its pulse is the run's, and the FIR chain's output is the same path without the
corners. Only where the tool axis stays: there the joints move in proportion along the line
and every move of the run needs the same feed, while a turning axis moves the rotary joints
unevenly and a long move takes one feed for all of it (near-pole.nc, 41 moves merged into 3,
planned 9-11 % slower: the moves away from the pole were slowed with those beside it).

A dropped waypoint may lie off the merged move by rounding (a 45 degree line printed to 0.1 um
is off by up to 0.07 um): by at most ``MERGE_SHARE`` of the tolerance in force and
``MERGE_MOST_MM`` / ``MERGE_MOST_RAD``. The deviation from the programmed polyline of any point
is then at most its deviation from the merged move plus that offset (the merged chord lies
within it of the polyline), so the tolerances of the merged move and of the corner before it
are tightened by the offset: the guarantee holds against the program as written.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fircnc.gcode import Program
from fircnc.measure import angle_between
from fircnc.rows import cross_rows, row_dot, row_norm, true_runs
from fircnc.search import furthest

MERGE_SHARE = 0.01  # of the tolerance in force: the most a dropped waypoint may lie off the merged move
MERGE_MOST_MM = 1e-3  # and at most this (mm)
MERGE_MOST_RAD = 1e-4  # its tool axis off the merged move's (rad)
MERGE_MOVES = 1024  # the most moves merged into one
MERGED = "waypoints on a straight line with one tool axis merged into one move"
_TINY = 1e-9  # mm: a move shorter than this has no direction


def merge_collinear(program: Program, position_tolerance: float, orientation_tolerance: float) -> Program:
    """``program`` with each run of collinear moves merged into one (module docstring).

    ``position_tolerance`` mm and ``orientation_tolerance`` rad: the command line's, in force
    where the program sets none (NaN). Moves merge where each waypoint dropped is between them
    (its projection on the merged move strictly after the last one's) within the offsets
    allowed, the tool axis turns by no more than that over the run, and the moves on both
    sides of it have the same feed (or are both rapids), no inverse time (G93), the same
    tolerances (both over zero), no exact stop or dwell at it.
    The merged move keeps its last move's line; the offsets tighten the tolerances of the
    merged move and of the one before it. Counted in ``counts`` (:data:`MERGED`)."""
    moves = program.move_count
    if moves < 2:
        return program
    tip, axis = program.tip, program.axis
    pos_tol = np.where(np.isnan(program.position_tolerance), position_tolerance, program.position_tolerance)
    ori_tol = np.where(np.isnan(program.orientation_tolerance), orientation_tolerance, program.orientation_tolerance)
    allow_p = np.minimum(MERGE_SHARE * pos_tol, MERGE_MOST_MM)
    allow_o = np.minimum(MERGE_SHARE * ori_tol, MERGE_MOST_RAD)
    before, after = slice(0, moves - 1), slice(1, moves)  # the moves into and out of each inner waypoint

    def same(values: np.ndarray) -> np.ndarray:
        return (values[before] == values[after]) | (np.isnan(values[before]) & np.isnan(values[after]))

    step = np.diff(tip, axis=0)
    length = row_norm(step)
    turn = angle_between(axis[:-1], axis[1:])  # how far each move turns the tool axis, rad
    joinable = (same(program.feed) & (program.rapid[before] == program.rapid[after])
                & np.isnan(program.duration[before]) & np.isnan(program.duration[after])
                & same(program.position_tolerance) & same(program.orientation_tolerance)
                & (pos_tol[before] > 0) & (ori_tol[before] > 0)
                & ~program.exact_stop[before] & (program.dwell[before] == 0)
                & (length[before] > _TINY) & (length[after] > _TINY)
                & (row_dot(step[before], step[after]) > 0)
                & (turn[before] <= allow_o[before]) & (turn[after] <= allow_o[before]))
    # necessary: each inner waypoint on the chord of its two neighbours
    if joinable.any():  # (only there: a reversal's neighbours may coincide, a chord of zero length)
        inner = np.where(joinable)[0]
        offset_p, offset_o, _ = _offsets(tip, axis, inner, inner + 2, inner + 1)
        joinable[inner] = (offset_p <= allow_p[before][inner]) & (offset_o <= allow_o[before][inner])
    if not joinable.any():
        return program
    keep = np.ones(moves + 1, dtype=bool)
    offset = np.zeros(moves)  # each kept move's offsets (mm, rad), by the index of its last original move
    offset_rad = np.zeros(moves)
    for lo, hi in true_runs(joinable):  # inner waypoints lo + 1 .. hi may go
        start, last = lo, hi + 1  # waypoints of the run's ends
        while start < last - 1:
            end, dp, do = _longest_chord(tip, axis, start, last, allow_p[start], allow_o[start])
            keep[start + 1:end] = False
            offset[end - 1], offset_rad[end - 1] = dp, do
            start = end
    kept = np.where(keep)[0]
    ends = kept[1:] - 1  # the last original move of each kept move

    def by_move(values: np.ndarray) -> np.ndarray:
        return values[ends]

    merged_p, merged_o = offset[ends], offset_rad[ends]
    # a corner's tolerance holds the samples of both its moves
    tighten_p = np.maximum(merged_p, np.append(merged_p[1:], 0.0))
    tighten_o = np.maximum(merged_o, np.append(merged_o[1:], 0.0))
    new_pos = np.where(tighten_p > 0, by_move(pos_tol) - tighten_p, by_move(program.position_tolerance))
    new_ori = np.where(tighten_o > 0, by_move(ori_tol) - tighten_o, by_move(program.orientation_tolerance))
    counts = dict(program.counts)
    counts[MERGED] = counts.get(MERGED, 0) + int((~keep).sum())
    return replace(program, tip=tip[kept], axis=axis[kept], lines=program.lines[kept],
                   feed=by_move(program.feed), duration=by_move(program.duration), rapid=by_move(program.rapid),
                   position_tolerance=new_pos, orientation_tolerance=new_ori,
                   exact_stop=by_move(program.exact_stop), dwell=by_move(program.dwell), counts=counts)


def _offsets(tip: np.ndarray, axis: np.ndarray, a: np.ndarray, b: np.ndarray,
             inner: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each waypoint ``inner[i]`` against the move from waypoint ``a[i]`` to ``b[i]``: its tool
    tip's distance (mm) from the move's point at its projection s on the tool-tip chord, the
    angle (rad) of its tool axis to the axis there ((1 - s) O_a + s O_b: P and Q move in step,
    so Q = P + H O lies on its chord at s where the axis is that one) and s."""
    chord = tip[b] - tip[a]
    s = row_dot(tip[inner] - tip[a], chord) / row_dot(chord, chord)
    off_p = row_norm(tip[inner] - tip[a] - s[:, None] * chord)
    along = (1.0 - s)[:, None] * axis[a] + s[:, None] * axis[b]
    off_o = np.arctan2(row_norm(cross_rows(along, axis[inner])), row_dot(along, axis[inner]))
    return off_p, off_o, s


def _fits(tip: np.ndarray, axis: np.ndarray, start: int, end: int, allow_p: float,
          allow_o: float) -> tuple[bool, float, float]:
    """Whether the waypoints between ``start`` and ``end`` lie on the move between them, in
    order (projections strictly increasing inside it), within the offsets allowed, and the tool
    axis turns by no more than ``allow_o`` from one end to the other; and the largest offsets
    (mm, rad)."""
    inner = np.arange(start + 1, end)
    n = len(inner)
    off_p, off_o, s = _offsets(tip, axis, np.full(n, start), np.full(n, end), inner)
    ordered = bool(np.all(np.diff(np.concatenate([[0.0], s, [1.0]])) > 0))
    turn = float(angle_between(axis[start][None], axis[end][None])[0])
    dp, do = float(off_p.max()), float(off_o.max())
    return ordered and dp <= allow_p and do <= allow_o and turn <= allow_o, dp, do


def _longest_chord(tip: np.ndarray, axis: np.ndarray, start: int, last: int, allow_p: float,
                   allow_o: float) -> tuple[int, float, float]:
    """The furthest waypoint ``end`` (start + 1 .. last, at most :data:`MERGE_MOVES` moves on)
    that the moves from ``start`` merge to, and the offsets (mm, rad): the chord is doubled while
    it fits, then bisected (:func:`~fircnc.search.furthest`: a chord that fits need not be the
    longest, but each is checked whole)."""
    def fits(span: int) -> tuple[bool, tuple[float, float]]:
        ok, p, o = _fits(tip, axis, start, start + span, allow_p, allow_o)
        return ok, (p, o)

    span, (dp, do) = furthest(fits, min(last, start + MERGE_MOVES) - start, (0.0, 0.0))
    return start + span, dp, do
