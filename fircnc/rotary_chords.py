"""Moves in rotary angles as chords of tool axes (TCP mode with rotary angles, G43.4). No I/O.

A controller in TCP mode turns the rotary joints of a move in angles together, linearly; the
planner interpolates tool axes along great circles (P and Q on their lines). So such a move
becomes the fewest chords whose great circles follow its joint path within a tolerance, and
where a limited axis runs at the end of its range the chords are kept inside it. Units: rad.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from fircnc.kinematics import forward_kinematics, rotary_solutions, singular_tool_axis, wrap_angle
from fircnc.machine import Machine
from fircnc.measure import angle_between
from fircnc.rows import cross_rows, row_norm
from fircnc.search import furthest
from fircnc.time_laws import quintic_turn_time

ROTARY_CHORD_TOLERANCE = 3e-4  # rad: a move in rotary angles becomes chords whose tool axes are this
# close to its joint-space path (3 um at a 10 mm tool offset; at 1e-4 an impeller post's steps of
# 0.5 deg in A and 2.7 deg in C became chords on a third of its moves and planned 10 % slower)
ROTARY_RAPID_CHORD_TOLERANCE = 3e-3  # rad, for a rapid (G0): a positioning move, not cut, whose chords
# need only follow the joint path's way round (a third of a typical tool-axis tolerance); fewer,
# longer chords run faster (a 360 deg unwind on head-bc: 128 chords 8.8 s, 25 chords 7.9 s)
ROTARY_CHORDS_MAX = 4096


def rotary_path(machine: Machine, before: np.ndarray, after: np.ndarray, rotary: list[int],
                tolerance: float = ROTARY_CHORD_TOLERANCE) -> list[np.ndarray]:
    """:func:`rotary_chords`' chord ends alone (joints, n_joints each; rad)."""
    return rotary_chords(machine, before, after, rotary, tolerance)[1]


def rotary_chords(machine: Machine, before: np.ndarray, after: np.ndarray, rotary: list[int],
                  tolerance: float = ROTARY_CHORD_TOLERANCE) -> tuple[np.ndarray, list[np.ndarray]]:
    """Joints (n_joints each; rad, linear joints 0) at the ends of the fewest equal chords (in
    the joint-space parameter) of a move from the rotary angles ``before`` to ``after`` (rad, of
    the joints ``rotary``) whose tool axes, interpolated along each chord's great circle, stay
    within ``tolerance`` (rad) of the axis the rotary joints give as they turn together
    linearly (a controller's TCP mode with rotary angles, G43.4): checked at each chord's middle.

    A limited rotary axis turns as programmed (C-20 after C340 is a turn of -360 deg: a post's
    unwind on an axis with cables, which keeps the tool vector but sweeps it round); an endless
    one the short way (as a modulo axis: C1 after C359 is +2 deg). Where the tool axis stays
    near the great circle between its ends (CAM moves of a degree or two; a turn of the free
    axis on a singularity, which keeps the tool vector) one chord: the move as given. Where a
    limited axis runs near a range end, the chords are kept inside the range
    (:func:`_chords_inside_range`). Where the joint path passes through a singularity, one chord
    ends there and those beside it are halved towards it (:func:`_refined_at_pole`). Returns each
    chord end's share of the move's joint-space parameter (n, increasing to 1) and the joints at
    the chord ends (n, n_joints each)."""
    low, high = machine.ranges()
    endless = ~np.isfinite(low[rotary])
    turn = np.where(endless, wrap_angle(after - before), after - before)
    count = len(machine.joints)

    def joints_at(s: np.ndarray) -> np.ndarray:
        q = np.zeros((len(s), count))
        q[:, rotary] = before + s[:, None] * turn
        return q

    # the tool axis turns at most sum|turn| per unit of the move's parameter and bends by at most
    # its square: it stays within sum|turn|^2 / 8 of its chord, as the great circle does, so
    # within a quarter of that square of the great circle (CAM steps: no kinematics to evaluate)
    near_great_circle = float(np.abs(turn).sum()) ** 2 / 4.0 <= tolerance

    def deviation(n: int) -> float:
        ends = forward_kinematics(machine, joints_at(np.arange(n + 1) / n))[1]
        middle = forward_kinematics(machine, joints_at((np.arange(n) + 0.5) / n))[1]
        chord = ends[:-1] + ends[1:]  # towards each chord's great-circle midpoint
        if (row_norm(chord) < 1e-9).any():  # a chord between opposite axes: no great circle to follow
            return math.inf
        return float(angle_between(chord, middle).max())

    n = 1
    if not near_great_circle and deviation(1) > tolerance:  # one past the most chords that are too few
        most = furthest(lambda k: (deviation(k) > tolerance, None), ROTARY_CHORDS_MAX, None)[0]
        n = min(most + 1, ROTARY_CHORDS_MAX)
    share = np.arange(n + 1) / n
    limited = np.isfinite(low[rotary]) | np.isfinite(high[rotary])
    margin = RANGE_MARGIN_CHORDS * tolerance
    room = np.minimum(np.minimum(before, after) - low[rotary], high[rotary] - np.maximum(before, after))
    at_range_end = bool((limited & (room < margin)).any())
    if n > 1 and not at_range_end:  # (the range's chords are moved from equal shares: kept apart)
        share = _refined_at_pole(machine, joints_at, share, rotary, turn)
    ends = joints_at(share)
    ends[0, rotary], ends[-1, rotary] = before, after  # as programmed (an endless axis not wrapped)
    if at_range_end:  # an axis at the end of its range: keep the chords inside it
        ends = _chords_inside_range(machine, joints_at, ends, rotary, tolerance)
        share = np.arange(len(ends)) / (len(ends) - 1)
    return share[1:], list(ends[1:])


POLE_KINK = math.radians(2.0)  # rad: the most the free axis turns on a chord beside a singularity it
# passes through (a B/C head's B through 0 with C turning: the chords' great circles meet the pole
# on two meridians, so the free axis must turn between them while the tool axis is on the pole;
# chords of 7.5 deg of C there planned a rapid in 4.24 s, refined to 2 deg 2.68 s, to 0.5 deg 3.01 s)
POLE_CROSSING = 1e-9  # rad: a joint path whose tool axis comes this near the singular one passes through it
POLE_POINTS = 1025  # points of the joint path searched for the crossing, before closing in on it
POLE_END = 1e-6  # of the move: a crossing this near either end is that end's (the start turn, a pole turn)


def _refined_at_pole(machine: Machine, joints_at: Callable[[np.ndarray], np.ndarray], share: np.ndarray,
                     rotary: list[int], turn: np.ndarray) -> np.ndarray:
    """Chord-end shares ``share`` (n + 1, 0 to 1) of a joint path (``joints_at``, turning the
    rotary joints ``rotary`` by ``turn`` rad) with one end where the path's tool axis passes
    through the singularity (within :data:`POLE_CROSSING`, strictly inside the move) and the
    chords beside it halved towards it until the free axis turns by at most :data:`POLE_KINK`
    on each: the planner follows great circles, which meet the pole on meridians, so the free
    axis turns between the two meridians on the pole (the inverse kinematics bridges it), by
    what it turns on the chords beside it. Unchanged where the path passes no singularity, and
    where the free axis carries the workpiece (a table's C): there its turn on the pole moves the
    linear joints round it by the tip's distance from its axis, and the short chords cost more
    than the smaller turn saves (random programs in rotary angles through the pole: head-bc 8 %
    and nutating-45 10 % shorter, trunnion-bc-offset 6 % longer, mixed-bc 4.5 % shorter but up
    to 10 % longer on one; see docs/details.md)."""
    free_name, pole = singular_tool_axis(machine)
    free = rotary.index(machine.index(free_name)) if machine.index(free_name) in rotary else None
    if free is None or abs(turn[free]) <= POLE_KINK * (share[1] - share[0]):
        return share
    if machine.joints[machine.index(free_name)].chain != "tool":
        return share

    def distance(s: np.ndarray) -> np.ndarray:  # the sine of the angle to the pole, either way
        return row_norm(cross_rows(forward_kinematics(machine, joints_at(s))[1], np.broadcast_to(pole, (len(s), 3))))

    grid = np.linspace(0.0, 1.0, POLE_POINTS)
    near = distance(grid)
    if near[1:-1].min() > float(np.abs(turn).sum()) / (POLE_POINTS - 1):
        return share  # (the tool axis turns at most sum |turn| over the move: no grid step reaches the pole)
    i = int(np.argmin(near[1:-1])) + 1
    lo, hi = grid[i - 1], grid[i + 1]
    for _ in range(100):  # ternary search on the minimum between the grid's neighbours
        third = (hi - lo) / 3.0
        left, right = distance(np.array([lo + third, hi - third]))
        lo, hi = (lo, hi - third) if left < right else (lo + third, hi)
    crossing = 0.5 * (lo + hi)
    if float(distance(np.array([crossing]))[0]) > POLE_CROSSING or not POLE_END < crossing < 1.0 - POLE_END:
        return share
    step = share[1] - share[0]
    extra = [crossing]
    while abs(turn[free]) * step > POLE_KINK:
        step /= 2.0
        extra += [crossing - step, crossing + step]
    extra = np.array(extra)
    out = np.unique(np.concatenate([share, extra[(extra > 0.0) & (extra < 1.0)]]))
    keep = np.concatenate([[True], np.diff(out) > 1e-9])  # (a programmed end within rounding of another)
    return out[keep]


POLE_TURN_GAIN = 4.0  # a move on the pole turned at rest where its free axis's turn takes this many times its programmed time


def turned_on_pole(machine: Machine, before: np.ndarray, after: np.ndarray, rotary: list[int], move_time: float,
                   tolerance: float) -> bool:
    """Whether a move in rotary angles whose joint path comes within ``tolerance`` (rad) of the
    singularity is better one great circle, a tool vector (which the inverse kinematics takes past
    the pole, on the other solution where in range), than chords along its joint path: where the
    free axis's programmed turn takes over :data:`POLE_TURN_GAIN` times the move's programmed time
    ``move_time`` (s) on a quintic at its limits (the chords would slow the move that much: a
    post's flip of C by 180 deg as B leaves 0 by 0.7 deg in a 0.5 mm move), and the great circle
    stays within ``tolerance`` of the tool axes the joint path gives."""
    free_name, pole = singular_tool_axis(machine)
    column = machine.index(free_name)
    if column not in rotary:
        return False
    turn = float(abs(after[rotary.index(column)] - before[rotary.index(column)]))
    limits = machine.limit_table()[column:column + 1]
    if quintic_turn_time(np.array([turn]), np.zeros(1), np.zeros(1), limits) <= POLE_TURN_GAIN * move_time:
        return False
    q = np.zeros((POLE_POINTS, len(machine.joints)))
    q[:, rotary] = before + np.linspace(0.0, 1.0, POLE_POINTS)[:, None] * (after - before)
    axes = forward_kinematics(machine, q)[1]
    near = row_norm(cross_rows(axes, np.broadcast_to(pole, axes.shape)))
    normal = np.cross(axes[0], axes[-1])
    if near.min() > tolerance or np.linalg.norm(normal) < 1e-12:
        return False
    off_circle = np.arcsin(np.clip(np.abs(axes @ (normal / np.linalg.norm(normal))), 0.0, 1.0))
    return float(off_circle.max()) <= tolerance

RANGE_MARGIN_CHORDS = 10  # a limited axis within this many chord tolerances of a range end is checked along the chords
RANGE_SAMPLES = 16  # points checked on each chord's great circle


def _chord_joints(machine: Machine, ends: np.ndarray, rotary: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The rotary joints (n, RANGE_SAMPLES - 1, len(rotary); rad) along the great circle of each
    of the n chords between the joints ``ends`` (n + 1, n_joints), on the solution nearest the
    joint-space line between the chord's ends, and that line at the same points."""
    axes = forward_kinematics(machine, ends)[1]
    u = (np.arange(1, RANGE_SAMPLES) / RANGE_SAMPLES)[None, :, None]
    chord = (1.0 - u) * axes[:-1, None, :] + u * axes[1:, None, :]  # normalised below: the planner's
    # interpolation of P and Q; the line between chord ends (under half a turn apart: an endless
    # axis's last end is as programmed, a whole turn off the path's)
    turns = wrap_angle(np.diff(ends[:, rotary], axis=0))
    rot = ends[0, rotary] + np.concatenate([np.zeros((1, len(rotary))), np.cumsum(turns, axis=0)])
    line = (1.0 - u) * rot[:-1, None, :] + u * rot[1:, None, :]
    flat = chord.reshape(-1, 3)
    angles = rotary_solutions(machine, flat / row_norm(flat)[:, None])[0]  # (m, 2 branches, 2 joints)
    near = line.reshape(-1, 1, len(rotary))
    along = near + wrap_angle(angles - near)  # each branch unwrapped about the line
    best = np.argmin(np.abs(along - near).sum(axis=2), axis=1)
    return along[np.arange(len(best)), best].reshape(line.shape), line


RANGE_END_MARGIN = 1.0 / 64.0  # of a chord's bulge: how far inside its range end its checked points keep
RANGE_ROUNDING = 1e-9  # rad: past a range end by rounding alone (an axis held at its range end)


def _chords_inside_range(machine: Machine, joints_at: Callable[[np.ndarray], np.ndarray], ends: np.ndarray,
                         rotary: list[int], tolerance: float) -> np.ndarray:
    """Chord ends ``ends`` (n + 1, n_joints; rad; ``joints_at`` gives the joint path at
    parameters in [0, 1], an endless axis the short way) moved so that no chord's great circle takes a
    limited rotary axis past its range: the great circle between two tool axes on a cone wider
    than 90 deg (A120 with C turning) bulges outwards by its sagitta s, and with the inner ends
    moved in by 4 s the chords from the programmed ends (at the range end) stay inside too
    (the joint along such a chord is about L - 4 s u + 4 s u (1 - u) <= L). Where that would
    leave the joint path by over ``tolerance`` (rad), the chords that pass it are halved first
    (those alone: beside a singularity, where the axis answers a chord's bulge steeply, halving
    every chord of a move made 9,728 of 38); a move of one chord becomes two. Returns ``ends``
    unchanged where nothing passes the range."""
    low, high = machine.ranges()
    lo, hi = low[rotary], high[rotary]
    first, last = ends[0].copy(), ends[-1].copy()
    base, pull = ends, np.zeros((len(ends) - 2, len(rotary)))
    share = np.arange(len(ends)) / (len(ends) - 1)  # each end's parameter along the move
    before = None  # the worst excess before the last pull
    for _ in range(8):
        ends = base.copy()
        ends[1:-1, rotary] = np.clip(base[1:-1, rotary], lo + pull, hi - pull)
        along, line = _chord_joints(machine, ends, rotary)
        # (n, len(rotary)), > 0: outside; by a share of the chord's bulge off its joint-space line,
        # since the points checked miss the very top of the bulge (by 1.7e-7 rad where they gave
        # 6.7e-10; a parabola's top lies within 1/256 of its height of the nearest of 16 points)
        bulge = np.abs(along - line).max(axis=1)
        excess = machine.past_range(along, rotary).max(axis=1) + RANGE_END_MARGIN * bulge - RANGE_ROUNDING
        if (excess <= 0.0).all():
            return ends
        if 5.0 * float(excess.max()) + float(pull.max(initial=0.0)) > tolerance or len(ends) == 2:
            out = (excess > 0.0).any(axis=1)
            share = np.sort(np.concatenate([share, 0.5 * (share[:-1] + share[1:])[out]]))
            base = joints_at(share)
            base[0], base[-1] = first, last
            pull, before = np.zeros((len(share) - 2, len(rotary))), None
            continue
        # the chords on both sides of each inner end: pulled in by 4 times their excess, or by
        # as much more as the last pull's answer says it takes (from a programmed end at the
        # range end a pull took away only a quarter of the excess: 8 pulls left 5.8e-7 rad)
        worst = float(excess.max())
        gain = 1.0 if before is None or worst >= before else min(1.2 * before / (before - worst), 100.0)
        pull += 4.0 * gain * np.maximum(np.maximum(excess[:-1], excess[1:]), 0.0)
        before = worst
    return ends
