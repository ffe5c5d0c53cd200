"""The streaming engine: plan, sample and hand on a program window by window.

A move's influence reaches only as far as the filters carry it (Td after its pulse ends), so a
long program is planned in windows of ``PlanOptions.window`` moves. Each window starts with the
last committed moves of the one before, frozen (their pulses, corners and start times, and the
joints already emitted just before the window's first tick), plans its new moves to rest at its
last waypoint, and emits the samples that only committed moves and corners shape:

    ticks from ceil(E_c * rate) up to ceil(E_c+1 * rate),   E_c+1 = s_(b-1) + Tv_(b-1),

where b-1 is the window's last move (no later move can start before E_c+1, since T_k <= Td).
Every emitted sample was measured by the window that emitted it with exactly the values it is
made of, so the guarantee (tolerances, joint limits) holds on the whole output; the window's
exact stop at its end is the fall-back the next window can always return to; where even that
cannot continue the committed motion within the limits (a stuck seam), the window before is
planned again, longer, so each window's block is handed on only once the next has planned.
Memory is bounded by the window, not the program. No I/O: input is an iterable of program pieces.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Iterator

import numpy as np

from fircnc.collinear import merge_collinear
from fircnc.fir import FirChain
from fircnc.gcode import Program, join_programs, program_slice, with_moves
from fircnc.kinematics import (BRIDGE_STENCIL, HISTORY_JUMP, UnreachableError, along_moves, bridge_reach,
                               forward_kinematics, inverse_kinematics, joints_along, linear_solve, rotary_solutions)
from fircnc.machine import Machine
from fircnc.planner import PlanOptions, WindowPlan, plan_window, programmed_pulses, waypoints_pq, window_cone
from fircnc.window import FixedPrefix, RepairExhausted, StuckSeam, WindowTooLong
from fircnc.measure import angle_between
from fircnc.rows import any_rows, unit_rows
from fircnc.pole_turns import start_turn
from fircnc.trajectory import Plan, Trajectory, first_tick_at, poses
from fircnc.unwind import hold_from, unwind_at_rapids, unwinds

LOOKAHEAD_WINDOWS = 50  # moves read ahead (in windows) to choose the rotary turns at the start,
LOOKAHEAD_MOVES = 2000  # and at least this many: a small window's 50 may miss where a branch leaves its range
SEAM_REACH = 4  # a window may grow to this many times its size to put its seam clear of a singularity
SEAM_REACH_MOVES = 200  # a small one further, to this many moves, where a clear seam lies there
MAX_BACKTRACKS = 4  # a window planned again after stuck seams at most this often, each time a window longer
HISTORY_TICKS = max(3, BRIDGE_STENCIL)  # joints carried on: the jerk's finite difference, a path bridge's stencil


@dataclass(frozen=True)
class Block:
    """What one window commits: its servo samples and its new moves.

    Samples: ``t`` (N) s, ``tip`` (N,3) mm, ``axis`` (N,3), ``joints`` (N,n) mm/rad, and the
    measured ``tip_error`` mm and ``axis_error`` rad, the move ``nearest`` each sample (index in
    the program) and its program ``line``. Moves ``[first_move, first_move + M)``:
    ``pulse``, ``start`` s, ``feed_scale``, ``exact_stop_pulse`` s, tolerances mm/rad, program
    ``lines``, ``programmed_tip`` (M, 3) mm their end points (the first block also the start,
    M + 1 rows), ``programmed_feed`` (M) mm/s (nan: rapid or G93), ``inverse_time`` (M) the G93
    moves (a programmed time); ``exact_stop_time`` s their
    share of the G61 cycle; corners ``[first_corner, first_corner + C)``: ``overlap`` s and the
    paper's corner errors at each blend midpoint, ``corner_distance`` mm and ``corner_angle`` rad
    (Eqs. 10-11); ``delays`` (M, n) s the filters of each new move. ``passes`` the window took;
    ``pole_turns`` how many new moves end in a stop to turn the free axis at rest on a pole;
    ``start_turn`` s the first block's turn at rest from the programmed start angles (see
    :func:`stream_plan`).
    """

    t: np.ndarray
    tip: np.ndarray
    axis: np.ndarray
    joints: np.ndarray
    tip_error: np.ndarray
    axis_error: np.ndarray
    nearest: np.ndarray
    line: np.ndarray
    first_move: int
    pulse: np.ndarray
    start: np.ndarray
    feed_scale: np.ndarray
    exact_stop_pulse: np.ndarray
    position_tolerance: np.ndarray
    orientation_tolerance: np.ndarray
    first_corner: int
    overlap: np.ndarray
    passes: int
    lines: np.ndarray
    programmed_tip: np.ndarray
    exact_stop_time: float
    programmed_feed: np.ndarray
    inverse_time: np.ndarray
    corner_distance: np.ndarray
    corner_angle: np.ndarray
    delays: np.ndarray
    pole_turns: int = 0
    start_turn: float = 0.0

    @property
    def end(self) -> np.ndarray:
        """(M) time each new move's filtered motion is complete, s."""
        return self.start + self.pulse + self.delays.sum(axis=1)


@dataclass(frozen=True)
class PlanResult(WindowPlan):
    """A whole program's plan, its samples, and what it took (the fields of a
    :class:`~fircnc.planner.WindowPlan` for all its windows): ``feed_scale`` is alpha per move
    (>= 1); ``exact_stop_duration`` the G61 cycle of the same feeds, s; the paper's corner
    errors at each blend midpoint, ``corner_distance`` mm and ``corner_angle`` rad (Eqs. 10-11)."""

    exact_stop_duration: float = 0.0
    windows: int = 1
    corner_distance: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    corner_angle: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)


def _clear_of_singularity(machine: Machine, program: Program, margin: float, held: bool = False) -> np.ndarray:
    """(K) moves whose tool axis stays ``margin`` rad away from a singularity, at both ends and
    halfway: a window seam there has no bridged free axis running across it. ``held``: moves
    with the tool axis exactly on the singularity (the free axis held, not bridged) count too."""
    middle = program.axis[:-1] + program.axis[1:]
    norm = np.linalg.norm(middle, axis=1, keepdims=True)
    middle = middle / np.where(norm > 0, norm, 1.0)

    def near(cone: float) -> tuple[np.ndarray, np.ndarray]:
        ends = any_rows(rotary_solutions(machine, program.axis, cone)[1])
        return ends, any_rows(rotary_solutions(machine, middle, cone)[1])

    ends, mids = near(margin)
    clear = ~(ends[:-1] | ends[1:] | mids | (norm[:, 0] == 0))
    if held:
        on_ends, on_mids = near(0.0)
        clear |= on_ends[:-1] & on_ends[1:] & on_mids
    return clear


def _seam(machine: Machine, program: Program, lowest: int, highest: int, furthest: int, margin: float,
          for_budget: bool = False) -> int | None:
    """Number of moves of the window: the largest in [lowest, highest] whose seam (the last move,
    the three before it and the next) is clear of singularities, else the smallest such up to
    ``furthest``, else None (a long stretch near the singularity, as a 3-axis program).
    ``for_budget`` (the windows the sample budget makes short): a seam fewer than three moves
    after the program's start may be clear too, and so may moves exactly on the singularity."""
    offset = max(lowest - 4, 0)
    clear = _clear_of_singularity(machine, program_slice(program, offset, min(furthest + 1, program.move_count)),
                                  margin, held=for_budget)

    def ok(end: int) -> bool:
        lo, hi = end - 4 - offset, end + 1 - offset
        return (lo >= 0 or (offset == 0 and for_budget)) and hi <= len(clear) and bool(clear[max(lo, 0):hi].all())

    for end in range(highest, lowest - 1, -1):
        if ok(end):
            return end
    for end in range(highest + 1, furthest + 1):
        if ok(end):
            return end
    return None


BRANCH_LOOKAHEAD_MOVES = 2000  # moves after a window whose path may choose its samples' solution (branch_lookahead)


def branch_lookahead(machine: Machine, buffer: Program, end: int, near: np.ndarray | None,
                     after: np.ndarray | None, margin: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The tool path after a window of the first ``end`` moves of ``buffer`` (tips and axes along
    the next :data:`BRANCH_LOOKAHEAD_MOVES` moves, :func:`~fircnc.kinematics.along_moves`) for its
    samples to choose their solution with it in view; None where that changes nothing.

    A window chooses its joints' solution and turns within the ranges over its own samples: at
    the start, and where it passes a singularity (a bridge onto the other solution, or the other
    way round). Where a rotary axis has a range, a choice in range for the window can leave no
    way on within the ranges for the moves after it (a head's C at 190 deg on the branch that
    climbs past 200, 'joint C cannot continue'): the next window could only jump from it. So
    where the window comes within ``margin`` rad of a singularity, its waypoints' joints are
    solved along its moves alone and with the moves after it (nearest the joints ``near``, or
    going on from the joints ``after``: :func:`~fircnc.kinematics.joints_along`), and the path
    after it is returned where the two end the window on another branch or turn and the longer
    one keeps within the ranges throughout."""
    low, high = machine.ranges()
    rot = machine.rotary_mask
    if end >= buffer.move_count or not (np.isfinite(low[rot]) | np.isfinite(high[rot])).any():
        return None
    if _clear_of_singularity(machine, program_slice(buffer, 0, end), margin).all():
        return None  # no singularity passed: the solution goes on as it starts
    stop = min(buffer.move_count, end + BRANCH_LOOKAHEAD_MOVES)
    tail_tip, tail_axis, _ = along_moves(machine, buffer.tip[end:stop + 1], buffer.axis[end:stop + 1])
    tail = tail_tip[1:], tail_axis[1:]
    tip, axis = buffer.tip[:end + 1], buffer.axis[:end + 1]
    points = along_moves(machine, tip, axis)
    try:
        own, _ = joints_along(machine, tip, axis, near, after, points=points)
        whole, in_range = joints_along(machine, tip, axis, near, after, tail, points)
    except UnreachableError:
        return None  # the planner names the line
    if not in_range or np.abs(own[-1, rot] - whole[-1, rot]).max() <= HISTORY_JUMP:
        return None
    return tail


LONG_MOVE_SHARE = 1.0  # a move whose programmed motion lasts over this share of a window's sample budget is split


def split_long_moves(program: Program, machine: Machine, options: PlanOptions) -> Program:
    """The program with each move whose programmed motion (pulse at the programmed feed plus
    the filter delay) lasts over ``LONG_MOVE_SHARE`` of ``options.window_samples`` ticks cut into
    equal pieces along it: P and Q = P + H O on their lines (Eq. 8), so the path is the same; the
    pieces keep the move's feed, line and tolerances (a G93 time in shares of its length), only
    the last its exact stop and dwell. Their corners are straight, blended over the whole filter
    delay (no deviation to bound), so the pulses run on as the one move's would, and each piece's
    samples fit a window (a move of 6,000 s at F10 was refused). Counted in ``counts``."""
    way = waypoints_pq(program, options.tool_offset)
    seconds = programmed_pulses(program, machine, way) + FirChain(options.fir_delays).total_delay
    most = LONG_MOVE_SHARE * options.window_samples / options.servo_rate
    pieces = np.maximum(np.ceil(seconds / most).astype(int), 1)
    if np.all(pieces == 1):
        return program
    move = np.repeat(np.arange(program.move_count), pieces)
    first = np.cumsum(pieces) - pieces
    share = (np.arange(len(move)) - first[move] + 1) / pieces[move]  # each piece's end along its move
    ends = way[move] + share[:, None] * (way[move + 1] - way[move])
    last = share >= 1.0
    ends[last] = way[move[last] + 1]  # the programmed end points exactly
    tip = np.vstack([program.tip[:1], ends[:, :3]])
    axis = np.vstack([program.axis[:1], unit_rows(ends[:, 3:] - ends[:, :3])])
    axis[1:][last] = program.axis[move[last] + 1]
    return with_moves(program, move, tip, axis, last, program.duration[move] / pieces[move], program.rapid[move],
                      ("long moves split into pieces that fit a window", int((pieces > 1).sum())))


def prepare_pieces(pieces: Iterable[Program], machine: Machine, options: PlanOptions) -> Iterator[Program]:
    """Consecutive pieces of a program as the planner runs them: in a program of tool vectors,
    limited rotary axes unwound at rapids where the motion would wind them past their ranges
    (:func:`~fircnc.unwind.unwind_at_rapids`, each piece from where the one before left them; a
    program in rotary angles follows its own unwinds); collinear runs merged into one move
    (:func:`~fircnc.collinear.merge_collinear`, with ``options.merge_collinear``), then long moves
    split to fit a window (:func:`split_long_moves`); each counted in ``counts``."""
    def prepared(program: Program) -> Program:
        if options.merge_collinear:
            program = merge_collinear(program, options.position_tolerance, options.orientation_tolerance)
        return split_long_moves(program, machine, options)

    pieces = iter(pieces)
    program = next(pieces, None)
    unwinding = program is not None and unwinds(program, machine)
    joints, held = None, None
    while program is not None:
        following = next(pieces, None)
        if not unwinding:
            yield prepared(program)
        else:
            program = program if held is None else join_programs(held, program)
            # a piece with more to come up to its last run of rapids, whose turn the block after
            # it decides; the last piece whole
            hold = None if following is None else hold_from(program)
            head, held = (program, None) if hold is None else (program_slice(program, 0, hold),
                                                                 program_slice(program, hold, program.move_count))
            if head.move_count or following is None:  # (a program of no moves stays one)
                head, joints = unwind_at_rapids(head, machine, joints)
                yield prepared(head)
        program = following


def prepare_program(program: Program, machine: Machine, options: PlanOptions) -> Program:
    """A whole program as the planner runs it (:func:`prepare_pieces`)."""
    pieces = prepare_pieces([program], machine, options)
    out = next(pieces)
    for piece in pieces:
        out = join_programs(out, piece)
    return out


def _moves_within(program: Program, machine: Machine, options: PlanOptions, frozen: int) -> int:
    """How many moves after the first ``frozen`` of ``program`` (at least one) last, at their programmed
    feeds from rest to rest, within ``options.window_samples`` servo ticks: a window's samples
    are held while it is planned, so long slow moves make a window of fewer moves."""
    pulse = programmed_pulses(program, machine, waypoints_pq(program, options.tool_offset))[frozen:]
    seconds = np.cumsum(pulse + FirChain(options.fir_delays).total_delay + program.dwell[frozen:])
    return max(int((seconds * options.servo_rate <= options.window_samples).sum()), 1)


@dataclass(frozen=True)
class _Held:
    """A planned window's block not yet handed on; the engine's state before it was planned
    (its fixed prefix, history, first move of its buffer and moves committed before it), the
    moves it planned (``end``, in its buffer) and those of its buffer the next window dropped."""

    block: Block
    fixed: FixedPrefix | None
    history: np.ndarray
    first_move: int
    committed_moves: int
    end: int
    dropped: Program


def stream_plan(pieces: Iterable[Program], machine: Machine, options: PlanOptions,
                progress: Callable[[str, int, int], None] | None = None) -> Iterator[Block]:
    """Plan consecutive program pieces (each starting at the last waypoint of the one before,
    each as :func:`prepare_program` makes it) window by window and yield one :class:`Block` per
    window (see the module docstring).

    Where the program gives rotary angles on its first point and its tool axis is singular there
    (``G0 A0 C0`` on an A/C table), the motion starts at them: the first block begins with the
    free axis's turn at rest to where the planned motion takes it (:func:`~fircnc.pole_turns.start_turn`),
    and everything after it is later by the turn's time."""
    source = iter(pieces)
    first = next(source, None)
    if first is None:
        return
    blocks = _stream_windows(itertools.chain([first], source), machine, options, progress)
    if first.start_joints is None:
        yield from blocks
        return
    block = next(blocks)
    programmed = linear_solve(machine, first.start_joints[None], first.tip[:1])[0]
    turn = start_turn(machine, first.tip[0], programmed, block.joints[0], options.servo_rate,
                      window_cone(program_slice(first, 0, min(first.move_count, options.window)), options))
    if not len(turn):
        yield block
        yield from blocks
        return
    yield _after_turn(block, turn, machine, options.servo_rate, first_block=True)
    for block in blocks:
        yield _after_turn(block, turn, machine, options.servo_rate)


def _after_turn(block: Block, turn: np.ndarray, machine: Machine, rate: float, first_block: bool = False) -> Block:
    """``block`` later by the start turn's time (``turn``, its joints at ``rate`` Hz); the first
    block also begins with the turn's samples, at rest on the first waypoint (errors 0)."""
    shift = len(turn) / rate
    later = replace(block, t=block.t + shift, start=block.start + shift)
    if not first_block:
        return later
    n = len(turn)
    tip, axis = forward_kinematics(machine, turn)
    return replace(later, t=np.concatenate([np.arange(n) / rate, later.t]), tip=np.concatenate([tip, block.tip]),
                   axis=np.concatenate([axis, block.axis]), joints=np.concatenate([turn, block.joints]),
                   tip_error=np.concatenate([np.zeros(n), block.tip_error]),
                   axis_error=np.concatenate([np.zeros(n), block.axis_error]),
                   nearest=np.concatenate([np.full(n, block.nearest[0]), block.nearest]),
                   line=np.concatenate([np.full(n, block.line[0]), block.line]),
                   exact_stop_time=block.exact_stop_time + shift, start_turn=shift)


def _in_lines(progress: Callable[[str, int, int], None] | None, buffer: Program, frozen: int,
              end: int) -> Callable[[str, int, int], None] | None:
    """``progress`` with the stage named by the program lines of the window's new moves
    [frozen, end) of ``buffer`` ("lines 120-388, blending"): a long program's passes restart
    with every window, and the lines say how far the planner has come."""
    if progress is None:
        return None
    lines = buffer.move_lines[frozen:end]
    where = f"lines {int(lines.min())}-{int(lines.max())}" if len(lines) else "window"
    return lambda stage, step, of: progress(f"{where}, {stage}", step, of)


def _stream_windows(pieces: Iterable[Program], machine: Machine, options: PlanOptions,
                    progress: Callable[[str, int, int], None] | None = None) -> Iterator[Block]:
    """:func:`stream_plan` without the start turn."""
    source = iter(pieces)
    rate = options.servo_rate
    window = max(int(options.window), 2)
    buffer: Program | None = None
    exhausted = False
    fixed: FixedPrefix | None = None
    history = np.empty((0, len(machine.joints)))
    first_move = 0  # global index of the buffer's first move
    committed_moves = 0
    cone = options.cone(np.array([options.orientation_tolerance]))
    lasting: int | None = None  # new moves the last try of this window found within the sample budget
    # the last window's block, held until the next window plans: where that one cannot continue
    # its motion (a stuck seam), the last window is planned again, longer, from where it began
    held: _Held | None = None
    beyond: int | None = None  # a window planned again must end after this move (of its buffer)
    backtracks: dict[int, int] = {}  # times the window starting after this many committed moves was planned again

    def fill(need: int) -> None:
        nonlocal buffer, exhausted
        while not exhausted and (buffer is None or buffer.move_count < need):
            piece = next(source, None)
            if piece is None:
                exhausted = True
            else:
                buffer = piece if buffer is None else join_programs(buffer, piece)

    while True:
        before = dict(fixed=fixed, history=history, first_move=first_move, committed_moves=committed_moves)
        frozen = 0 if fixed is None else len(fixed.pulse)
        far = frozen + max(SEAM_REACH * window, SEAM_REACH_MOVES)
        fill(far + 1 if fixed is not None else max(LOOKAHEAD_WINDOWS * window, LOOKAHEAD_MOVES, far + 1))
        if buffer is None:
            return
        reach = frozen + SEAM_REACH * window
        end = buffer.move_count if exhausted and buffer.move_count <= frozen + window else None
        # the blend may bring the tool axis nearer the singularity than the program by the
        # tolerance; the free axis may be bridged within bridge_reach(cone)
        tolerance = np.nanmax(np.append(buffer.orientation_tolerance, options.orientation_tolerance))
        seam_margin = bridge_reach(cone) + float(tolerance) + 0.005
        if end is None:
            # a small window looks further: a seam cut where the free axis is bridged would not join up
            end = _seam(machine, buffer, frozen + max(window // 2, 1), frozen + window,
                        min(far, buffer.move_count - 1), seam_margin)
        if end is None:  # no clear seam in reach: the whole stretch, or as much of it as allowed
            end = buffer.move_count if exhausted and buffer.move_count <= reach else reach
        if beyond is not None:  # planned again after a stuck seam at ``beyond``: a window further on
            end = _seam(machine, buffer, beyond + 1, beyond + window, min(far, buffer.move_count - 1), seam_margin) \
                or beyond + window
            end, beyond = min(end, buffer.move_count), None
        # a window's samples are held while it is planned: fewer moves where they would last long,
        # at a seam clear of singularities (else the window as chosen, which the hard limit guards)
        # (the moves in reach only: a buffer read far ahead must not cost every window)
        retry, cap = lasting is not None, frozen + (lasting or _moves_within(
            program_slice(buffer, 0, min(far + 1, buffer.move_count)), machine, options, frozen))
        lasting = None
        shorter = _seam(machine, buffer, frozen + 1, cap, cap, seam_margin, for_budget=True) if end > cap else None
        end = end if shorter is None else shorter
        shrinkable = end > frozen + 1 and not (retry and shorter is None)  # else it would only fail again
        last = exhausted and end == buffer.move_count
        start_joints = None
        if fixed is None:  # branch and turns of the rotary axes chosen for all the motion in sight
            try:  # (from the rotary angles programmed on the first point, where it gives them)
                # a program in rotary angles gives its joint path (its chords follow it, through a
                # pole where it crosses one); tool vectors only their path, whose samples keep
                # their solution beside a pole where the waypoints alone may step to the other
                start_joints = inverse_kinematics(machine, buffer.tip, buffer.axis, start=buffer.start_joints)[0] \
                    if buffer.start_joints is not None else joints_along(machine, buffer.tip, buffer.axis)[0][0]
            except UnreachableError:
                pass  # plan_window names the line
        lookahead = None if last else branch_lookahead(machine, buffer, end, start_joints,
                                                       None if fixed is None else history[-1], seam_margin)
        try:
            result: WindowPlan = plan_window(program_slice(buffer, 0, end), machine, options, fixed,
                                             _in_lines(progress, buffer, frozen, end), start_joints,
                                             ends_program=last, shrinkable=shrinkable, lookahead=lookahead)
        except WindowTooLong as too_long:  # slowed by the limits beyond the sample budget: fewer moves
            lasting = min(too_long.moves, end - frozen - 1)
            continue
        except (StuckSeam, RepairExhausted):  # (a repair may fail where a bridge continues the seam)
            if held is None or backtracks.get(held.committed_moves, 0) >= MAX_BACKTRACKS:
                raise
            backtracks[held.committed_moves] = backtracks.get(held.committed_moves, 0) + 1
            buffer = join_programs(held.dropped, buffer)
            fixed, history, first_move, committed_moves = held.fixed, held.history, held.first_move, held.committed_moves
            beyond, held, lasting = held.end, None, None
            continue
        plan = result.plan
        tick_from = 0 if fixed is None else first_tick_at(fixed.check_from, rate)
        next_from = np.inf if last else float(plan.start[end - 1] + plan.pulse[end - 1])
        traj = result.trajectory
        ticks = np.rint(traj.t * rate).astype(np.int64)
        keep = ticks >= tick_from
        if not last:
            keep &= ticks < first_tick_at(next_from, rate)
        first_corner = max(frozen - 1, 0)
        corners = np.arange(first_corner, end - 1)
        mid_tip, mid_axis = poses(plan, plan.start[corners + 1] + 0.5 * plan.overlap[corners])
        block = Block(
            t=traj.t[keep], tip=traj.tip[keep], axis=traj.axis[keep], joints=traj.joints[keep],
            tip_error=result.tip_error[keep], axis_error=result.axis_error[keep],
            nearest=first_move + result.nearest[keep], line=buffer.move_lines[result.nearest[keep]],
            first_move=committed_moves, pulse=plan.pulse[frozen:end], start=plan.start[frozen:end],
            feed_scale=result.feed_scale[frozen:end], exact_stop_pulse=result.exact_stop_pulse,
            position_tolerance=result.position_tolerance[frozen:end],
            orientation_tolerance=result.orientation_tolerance[frozen:end],
            first_corner=first_move + first_corner, overlap=plan.overlap[first_corner:end - 1],
            passes=result.passes, lines=buffer.move_lines[frozen:end],
            programmed_tip=buffer.tip[(frozen + 1 if fixed is not None else 0):end + 1],
            exact_stop_time=_exact_stop_time(result, plan, frozen, end, last),
            delays=plan.move_delays[frozen:end],
            pole_turns=int((result.dwell[frozen:end] > buffer.dwell[frozen:end]).sum()),
            programmed_feed=buffer.feed[frozen:end], inverse_time=np.isfinite(buffer.duration[frozen:end]),
            corner_distance=np.linalg.norm(mid_tip - buffer.tip[corners + 1], axis=1),
            corner_angle=angle_between(mid_axis, buffer.axis[corners + 1]))
        if held is not None:
            yield held.block
        committed_moves += end - frozen
        if last:
            yield block
            return
        history = np.concatenate([history, block.joints])[-HISTORY_TICKS:]
        lead_tip, lead_axis = (None, None) if fixed is None else (fixed.lead_tip, fixed.lead_axis)
        first_tick = first_tick_at(next_from, rate) - len(history)
        # the next window starts at the first move still under way at its first tick
        complete = np.maximum.accumulate(plan.end) <= first_tick / rate
        keep_from = min(int(complete[:end - 1].sum()), end - 1)
        fixed = FixedPrefix(pulse=plan.pulse[keep_from:end], overlap=plan.overlap[keep_from:end - 1],
                            scale=result.feed_scale[keep_from:end], origin=float(plan.start[keep_from]),
                            check_from=next_from, history=history,
                            delays=None if plan.delays is None else plan.delays[keep_from:end],
                            lead_tip=buffer.tip[keep_from - 1] if keep_from else lead_tip,
                            lead_axis=buffer.axis[keep_from - 1] if keep_from else lead_axis)
        held = _Held(block=block, end=end, dropped=program_slice(buffer, 0, keep_from), **before)
        buffer = program_slice(buffer, keep_from, buffer.move_count)
        first_move += keep_from


def _exact_stop_time(result: WindowPlan, plan: Plan, frozen: int, end: int, last: bool) -> float:
    """The new moves' share (s) of the G61 cycle: at the exact-stop feeds on the window's
    filters, or the plan's own where it stops at every new corner and is shorter (on the moves'
    own filters: the plan is then the exact stop)."""
    dwell = float(result.dwell[frozen:end - 1 if last else end].sum())
    chain = float((result.exact_stop_pulse + result.exact_stop_delay).sum()) + dwell
    if np.any(plan.overlap[max(frozen - 1, 0):end - 1] > 0):
        return chain
    return min(chain, float((plan.end - plan.start)[frozen:end].sum()) + dwell)


def collect(blocks: Iterable[Block], program: Program, machine: Machine, options: PlanOptions) -> PlanResult:
    """The blocks of a whole program gathered into one :class:`PlanResult`."""
    blocks = list(blocks)
    fir = FirChain(options.fir_delays)
    cat = lambda name: np.concatenate([getattr(b, name) for b in blocks])  # noqa: E731
    delays = cat("delays")
    plan = Plan(np.hstack([program.tip, program.tip + options.tool_offset * program.axis]), cat("start"),
                cat("pulse"), cat("overlap"), fir, options.tool_offset, program.move_lines, program.feed,
                None if np.all(delays == np.array(fir.delays)) else delays)
    traj = Trajectory(cat("t"), cat("tip"), cat("axis"), cat("joints"), machine.joint_names, options.servo_rate)
    return PlanResult(plan, traj, cat("feed_scale"), cat("position_tolerance"), cat("orientation_tolerance"),
                      max(b.passes for b in blocks), cat("exact_stop_pulse"), cat("tip_error"), cat("axis_error"),
                      cat("nearest"), exact_stop_duration=float(sum(b.exact_stop_time for b in blocks)),
                      windows=len(blocks), corner_distance=cat("corner_distance"), corner_angle=cat("corner_angle"))


def plan_program(program: Program, machine: Machine, options: PlanOptions,
                 progress: Callable[[str, int, int], None] | None = None) -> PlanResult:
    """Plan a whole program in memory (:func:`prepare_program`, then :func:`stream_plan` collected
    into one :class:`PlanResult`, whose plan is on the prepared program's moves)."""
    prepared = prepare_program(program, machine, options)
    return collect(stream_plan([prepared], machine, options, progress), prepared, machine, options)
