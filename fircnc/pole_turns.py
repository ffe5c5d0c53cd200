"""Turning the free rotary axis at rest where the tool axis stops on a singularity.

Where a program's tool axis comes to the pole of the rotary axes (the vertical of an A/C
table) and leaves it in another direction, the free axis (C) must turn by the change of
direction while the tool axis is inside the singular cone, where the inverse kinematics
bridges it (:func:`fircnc.kinematics.inverse_kinematics`). Inside the cone the path is short,
so at the programmed feed that turn would be far too fast, and the feed scaling slows both
moves whole, by up to thousands. Stopping exactly on the pole waypoint and dwelling there for
the time the turn needs puts the turn where no tool motion waits on it: the bridged run then
spans the dwell, the moves keep their feeds, and the tool tip stays on the waypoint, so the
tolerances hold. Pure math, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fircnc.gcode import Program
from fircnc.kinematics import (UnreachableError, bridge_reach, forward_kinematics, inverse_kinematics,
                               joints_along, linear_solve, rotary_solutions)
from fircnc.measure import angle_between
from fircnc.machine import Machine
from fircnc.rows import true_runs
from fircnc.time_laws import QUINTIC_ACCELERATION, QUINTIC_JERK, QUINTIC_VELOCITY, quintic_turn_time  # noqa: F401

TURN_POINTS = 65  # points of the free axis's turn on which the following joints' derivatives are taken
ALONG_POINTS = 64  # points per move on which the share of the move inside the cone is found
TURN_MARGIN = 1.1  # the dwell over the quintic turn's own time (the bridge also spans the cone's path)
TURN_GAIN = 4.0  # the estimated slow-down a turn at rest must beat, over its cost (the estimate is rough)

def _turn_time(path: np.ndarray, limits: np.ndarray) -> float:
    """Time (s) of a turn at rest along the joint path ``path`` (TURN_POINTS, n; mm, rad, evenly
    in the path parameter): :func:`quintic_turn_time` on its derivatives, ``TURN_MARGIN`` over it."""
    step = 1.0 / (len(path) - 1)
    d1 = np.gradient(path, step, axis=0)
    d2 = np.gradient(d1, step, axis=0)
    d3 = np.gradient(d2, step, axis=0)
    return TURN_MARGIN * quintic_turn_time(np.abs(d1).max(axis=0), np.abs(d2).max(axis=0), np.abs(d3).max(axis=0),
                                           limits)


def _inside_share(program: Program, move: int, cone: float, machine: Machine, tool_offset: float,
                  from_end: bool) -> float:
    """Share (0..1) of ``move``'s length next to its end (``from_end``) or start whose tool axis
    (interpolated as the planner does, Q = P + H O linear, H = ``tool_offset`` mm) is inside
    the singular cone."""
    s = np.linspace(0.0, 1.0, ALONG_POINTS + 1)[:, None]
    tip = program.tip[move] + s * (program.tip[move + 1] - program.tip[move])
    q_way = program.tip[move:move + 2] + tool_offset * program.axis[move:move + 2]  # Q of this move only
    axis = q_way[0] + s * (q_way[1] - q_way[0]) - tip
    _, free, _ = rotary_solutions(machine, axis / np.linalg.norm(axis, axis=1, keepdims=True), cone)
    inside = free[:, 0].any(axis=1)
    run = inside[::-1] if from_end else inside
    outside = np.where(~run)[0]
    return float((outside[0] if len(outside) else ALONG_POINTS) / ALONG_POINTS)


@dataclass(frozen=True)
class PoleTurns:
    """The turns at rest a program could take (see :func:`pole_turn_costs`): per move (at its
    end) ``need`` s, the dwell the turn takes (0: no candidate), and ``slow_down`` s, the estimated
    extra time of the moves slowed instead."""

    need: np.ndarray
    slow_down: np.ndarray

    def dwells(self, total_delay: float, gain: float = TURN_GAIN) -> np.ndarray:
        """Dwell (s, per move) of each turn taken at rest: where ``gain`` times the dwell plus
        ``total_delay`` s of stopping is less than the slow-down (``gain`` 0: every candidate)."""
        return np.where((self.need > 0) & (gain * (self.need + total_delay) < self.slow_down), self.need, 0.0)


def pole_turn_dwells(program: Program, machine: Machine, cone: float, tool_offset: float,
                     total_delay: float, free_from: int = 0, gain: float = TURN_GAIN) -> np.ndarray:
    """Dwell (s, per move: at its end, after an exact stop there) where the tool axis stops on a
    singularity and the free axis turns at rest faster than inside the cone at the programmed
    feeds; 0 elsewhere: :meth:`PoleTurns.dwells` of :func:`pole_turn_costs`."""
    return pole_turn_costs(program, machine, cone, tool_offset, free_from).dwells(total_delay, gain)


def pole_turn_costs(program: Program, machine: Machine, cone: float, tool_offset: float,
                    free_from: int = 0, start: np.ndarray | None = None, after: np.ndarray | None = None,
                    lookahead: tuple[np.ndarray, np.ndarray] | None = None) -> PoleTurns:
    """The turns of the free axis at rest on a pole a program could take, and what each saves.

    Each run of consecutive waypoints within ``cone`` rad of a singularity, with a
    waypoint outside it on both sides, qualifies where the moves from the one before to the one
    after are feed moves (G94) and its first corner is free (its move index at least
    ``free_from``, i.e. not committed). The turn is the free axis's change from its value on the
    waypoint before the run to its value on the one after (which the bridge spans), with the
    tool tip held on the run's first waypoint, where it is taken (the linear joints following,
    :func:`quintic_turn_time`). A candidate is one that does not fit the path inside the cone at
    the programmed feeds; its slow-down is the extra time of the moves slowed so that their path
    inside the cone lasts as long.

    The joints on the waypoints follow one solution along all the moves, chosen within the
    ranges (for the tool path ``lookahead`` after the program too), nearest the joints ``start``
    or going on from ``after`` (:func:`~fircnc.kinematics.joints_along`): where a range forces
    the free axis round by half a turn at a pole that the tool axis passes straight through, or
    by a whole turn the other way, that turn is the one taken at rest (the waypoints alone would
    see none). Where the moves leave the rotary axes' reach, each run's own waypoints are solved.
    """
    moves = program.move_count
    need_at, slow_at = np.zeros(moves), np.zeros(moves)
    if moves < 2:
        return PoleTurns(need_at, slow_at)
    _, free, unreachable = rotary_solutions(machine, program.axis, cone)
    singular = free[:, 0].any(axis=1) & ~unreachable
    feed = np.where(program.rapid | ~np.isfinite(program.feed), np.nan, program.feed)
    limits = machine.limit_table()
    rot = np.where(machine.rotary_mask)[0]
    length = np.linalg.norm(np.diff(program.tip, axis=0), axis=1)
    # each run [a, b) of waypoints inside the cone with a waypoint outside on both sides: the
    # turn at rest on its first (the end of move a - 1), from the free axis's value on waypoint
    # a - 1 to its value on waypoint b; the moves between stay inside the cone (a spherical cap
    # is convex), bridged from the turned value on
    along, solved = None, False  # the waypoints' joints along all the moves, once a run needs them
    for a, b in true_runs(singular):
        if a < 1 or b > moves or a - 1 < free_from or not np.isfinite(feed[a - 1:b]).all():
            continue
        if not solved:
            try:
                along = joints_along(machine, program.tip, program.axis, start, after, lookahead)[0]
            except UnreachableError:
                pass
            solved = True
        try:
            q = along[a - 1:b + 1] if along is not None else \
                inverse_kinematics(machine, program.tip[a - 1:b + 1], program.axis[a - 1:b + 1])
        except UnreachableError:
            continue
        free_col = rot[int(np.argmax(free[a, 0]))]
        turn = q[-1, free_col] - q[0, free_col]
        if abs(turn) < 1e-9:
            continue
        path = np.repeat(q[1:2], TURN_POINTS, axis=0)
        path[:, free_col] = q[0, free_col] + np.linspace(0.0, turn, TURN_POINTS)
        path = linear_solve(machine, path, np.repeat(program.tip[a:a + 1], TURN_POINTS, axis=0))
        need = _turn_time(path, limits)
        times = length[a - 1:b] / feed[a - 1:b]  # moves a - 1 .. b - 1 at their programmed feeds
        inside = (_inside_share(program, a - 1, cone, machine, tool_offset, from_end=True) * times[0]
                  + float(times[1:-1].sum())
                  + _inside_share(program, b - 1, cone, machine, tool_offset, from_end=False) * times[-1])
        if need <= inside:
            continue  # the turn fits the path inside the cone at the programmed feeds
        need_at[a - 1] = need
        slow_at[a - 1] = (need / max(inside, 1e-9) - 1.0) * float(times.sum())
    return PoleTurns(need_at, slow_at)


def start_turn(machine: Machine, tip: np.ndarray, programmed: np.ndarray, planned: np.ndarray,
               rate: float, cone: float = 0.0) -> np.ndarray:
    """Joints (N, n; mm, rad) of the turn at rest at the program's start from the ``programmed``
    joints to the ``planned`` first joints of its motion, sampled at ``rate`` Hz from the first
    (t = 0) to the one before ``planned``; (0, n) where there is nothing to turn.

    At a singular first tool axis (the vertical of an A/C table) the program's rotary angles
    (``G0 A0 C0``) leave the free axis where the program put it, and the planned motion takes it
    from where its bridge starts: the rotary axes turn between them with the tool tip held on
    ``tip`` (mm; the linear joints follow), a quintic smoothstep in time within the joint limits
    (:func:`quintic_turn_time`, ``TURN_MARGIN`` over it). So too where the programmed axis is
    within the bridge's reach of a singularity for the window's ``cone`` (rad) and the planned
    one within twice the cone of it, the bridge's share of the tolerance (B0.5 C0 on a B/C table
    whose bridge starts the motion at C-5.5 deg: both axes turn, the tool axis by under the
    cone; the motion jumped there at t = 0 before), where the turn's tool axis stays within twice
    the cone of the programmed one throughout (A-2.2 C20 to the other branch's A2.2 C-160
    through the vertical swept it 0.039 rad away, over a 0.03 rad tolerance: the motion still
    starts on the planned branch there). Elsewhere the programmed and planned joints
    are the same pose only where they are equal (the planned motion already starts from the
    programmed branch)."""
    rot = np.where(machine.rotary_mask)[0]
    turn = planned[rot] - programmed[rot]
    if not (np.abs(turn) > 1e-9).any():
        return np.empty((0, len(programmed)))
    axes = forward_kinematics(machine, np.stack([programmed, planned]))[1]
    _, free, _ = rotary_solutions(machine, axes[:1], bridge_reach(cone))
    if not free[0, 0].any() or angle_between(axes[:1], axes[1:])[0] > 2.0 * cone + 1e-12:
        return np.empty((0, len(programmed)))

    def path(s: np.ndarray) -> np.ndarray:
        q = np.repeat(programmed[None], len(s), axis=0)
        q[:, rot] += s[:, None] * turn
        return linear_solve(machine, q, np.repeat(tip[None], len(s), axis=0))

    points = path(np.linspace(0.0, 1.0, TURN_POINTS))
    swept = angle_between(forward_kinematics(machine, points)[1], np.repeat(axes[:1], len(points), axis=0))
    if swept.max() > 2.0 * cone + 1e-12:  # (a turn between branches through the pole: the plan jumps instead)
        return np.empty((0, len(programmed)))
    seconds = _turn_time(points, machine.limit_table())
    ticks = max(int(np.ceil(seconds * rate)), 1)
    u = np.arange(ticks) / ticks
    return path(u * u * u * (10.0 + u * (6.0 * u - 15.0)))
