"""The FIR corner-smoothing planner of a window of moves: pulses timed at the corners
(:mod:`fircnc.corners`, Eqs. 9, 12-13) on feeds scaled to the joint limits
(:mod:`fircnc.feed_scaling`, Eqs. 14-15), then measured and repaired.

Data flow: :class:`~fircnc.gcode.Program` -> waypoints on P and Q -> pulse durations scaled to
the joint limits -> overlapping times at the corners -> :class:`~fircnc.trajectory.Plan`,
then measured on its servo-rate samples and repaired locally until every sample is within the
tolerances and the joint limits. Units: mm, s, rad. No I/O.

The window's shared state and how one plan of it is sampled and measured are in
:mod:`fircnc.window`; the exact-stop feed scaling every blended plan starts from, in
:mod:`fircnc.exact_stop`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from fircnc.errors import FircncError
from fircnc.exact_stop import ExactStop, exact_stop_scale, own_filters, with_own_filters
from fircnc.fir import ONE_FILTER, FirChain
from fircnc.gcode import Program
from fircnc import repair
from fircnc.corners import corner_overlaps
from fircnc.feed_scaling import LIMIT_MARGIN, TIME_SCALING_ORDER, feed_scale_step, move_limit_ratios, observed_order
from fircnc.kinematics import TWO_PI, rotary_solutions
from fircnc.machine import MAX_SERVO_RATE, Machine
from fircnc.pole_turns import TURN_GAIN, pole_turn_costs
from fircnc.measure import leading_limit_ratios, worst_limit_ratios
from fircnc.rows import max_last, max_rows
from fircnc.trajectory import Plan, Trajectory, active_range, dilate, first_tick_at
from fircnc.window import (CRAWL_REACH, FeedCollapse, FeedCrawl, FeedUnanswered, FixedPrefix, Measured, RepairExhausted,
                           StuckSeam, Window, WindowTooLong)

_TINY = 1e-9
SINGULAR_CONE_SHARE = 0.5  # of the orientation tolerance: the cone where a free axis is bridged
RANGE_SLACK = 1e-9  # rad or mm: a joint this far past its range end is in it (rounding)
RANGE_SHRINK = 0.5  # the overlap factor of a blended corner near a sample past a joint's range end
DWELL_STRETCH = (1.5, 2.25)  # longer turns at rest tried, in turn, where a window does not plan with them
OWN_STOP_MARGIN = 1.05  # an exact stop on own filters is planned where its model estimate is this close
OWN_STOP_GIVE_UP = 4.0  # the own-filter exact stop is given up where a step's plan is this many blends long
STOP_TRIES = 6  # measurements of that exact stop in sequence, each stretching the moves over a limit
REFINE_TRIES = 6  # measured trials of speeding up moves the repair cut deeper than needed
REFINE_GAP = 1.05  # a move is sped up while its scale is this far above the programmed feed or its last cut
REFINE_BELOW = 0.9  # and its worst joint ratio in the accepted plan below this
REFINE_GAIN = 0.01  # a trial is measured only where it would shorten the window by this share
REFINE_AIM = 0.95  # and no faster than its worst ratio there says (the ratios follow the feed linearly, Eq. 15)
REFINE_RAMP = 1.5  # and at most this many times as much as its neighbour across a blended corner


@dataclass(frozen=True)
class PlanOptions:
    """What the user asks of the planner.

    ``position_tolerance`` mm and ``orientation_tolerance`` rad at each corner (where the
    program gives none); ``tolerance_mode`` is ``"corner"`` (the paper: distance from the corner
    point to the blend) or ``"contour"`` (deviation from the programmed path). ``fir_delays``
    in s, ``servo_rate`` Hz, ``tool_offset`` H mm. ``repair`` runs the measured guarantee;
    ``window`` is the number of moves planned at once (see :mod:`fircnc.engine`), fewer where
    their motion would last over ``window_samples`` servo ticks (memory grows with a window's samples);
    ``own_filters``: a move with exact stops on both sides takes the shortest filters its
    limits allow (off, and with other than two ``fir_delays``: every move on them, the paper's scheme); ``refine``: after the
    repair, moves it cut deeper than needed are sped up again in measured trials;
    ``pole_turns``: where the tool axis stops on a singularity and leaves it in another
    direction, stop there and turn the free axis at rest when that beats slowing both moves
    (:mod:`fircnc.pole_turns`); ``merge_collinear``: runs of moves on one straight line become
    one move (:mod:`fircnc.collinear`). The default is contour: what a machinist measures and what LinuxCNC's G64 P bounds.
    ``rapid_fir_delays`` (s): the filters of rapids that blend (the machine's
    ``controller.rapid_fir``), see :meth:`rapid_filters`.
    """

    position_tolerance: float = 0.3
    orientation_tolerance: float = 0.03
    tolerance_mode: str = "contour"
    fir_delays: tuple[float, ...] = (0.100, 0.060)
    servo_rate: float = 1000.0
    tool_offset: float = 1.0
    repair: bool = True
    max_passes: int = 60
    singular_cone: float | None = None
    window: int = 400
    window_samples: int = 500_000
    own_filters: bool = True
    refine: bool = True
    pole_turns: bool = True
    merge_collinear: bool = True
    rapid_fir_delays: tuple[float, ...] | None = None

    def rapid_filters(self) -> tuple[float, ...] | None:
        """The FIR delays (s) of rapids that blend, or None where they run on ``fir_delays``: with
        fixed filters (``own_filters`` off, the paper's scheme) or a chain of another length."""
        delays = self.rapid_fir_delays
        if delays is None or not self.own_filters or len(delays) != len(self.fir_delays):
            return None
        return tuple(delays)

    def __post_init__(self) -> None:
        """Refuse what no plan can honour (a library caller passing nan or a negative tolerance
        would otherwise meet a vague refusal far downstream)."""
        for name in ("position_tolerance", "orientation_tolerance", "tool_offset"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.servo_rate) and 0 < self.servo_rate <= MAX_SERVO_RATE):
            raise ValueError(f"servo_rate must be in (0, {MAX_SERVO_RATE:g}] Hz, got {self.servo_rate!r}")
        if self.tolerance_mode not in ("corner", "contour"):
            raise ValueError(f"tolerance_mode must be 'corner' or 'contour', got {self.tolerance_mode!r}")
        if self.window < 2:
            raise ValueError(f"window must be at least 2 moves, got {self.window!r}")

    def cone(self, orientation_tolerances: np.ndarray) -> float:
        """Cone (rad) around a singularity where the free rotary axis is bridged: half the
        tightest positive orientation tolerance, so the axis error it adds (at most about twice
        the cone, far less where the path passes near the pole) stays within the tolerance. A
        blend brings the tool axis past a pole it programmed through by up to the tolerance:
        a wider cone carries more of those near misses smoothly instead of swinging the free
        axis round at the feed (which the feed scaling would have to slow down for)."""
        if self.singular_cone is not None:
            return self.singular_cone
        positive = orientation_tolerances[orientation_tolerances > 0]
        return SINGULAR_CONE_SHARE * float(positive.min()) if len(positive) else 1e-4

    @classmethod
    def for_machine(cls, machine: Machine, **overrides) -> "PlanOptions":
        c = machine.controller
        base = dict(position_tolerance=c.position_tolerance, orientation_tolerance=c.orientation_tolerance,
                    fir_delays=c.fir_delays, servo_rate=c.servo_rate, tool_offset=c.tool_offset,
                    rapid_fir_delays=c.rapid_fir)
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**base)


def _first_unreachable(machine: Machine, program: Program) -> int | None:
    """Index of the first waypoint whose tool axis no in-range rotary setting reaches."""
    angles, _, unreachable = rotary_solutions(machine, program.axis)
    low, high = machine.ranges()
    rot = np.where(machine.rotary_mask)[0]
    lo, hi = low[rot], high[rot]
    two_pi = 2 * np.pi
    # an angle fits if some whole-turn shift puts it in range
    fits = (np.ceil((lo - angles) / two_pi) * two_pi + angles <= hi + 1e-9) | ~np.isfinite(lo)
    ok = fits.all(axis=2).any(axis=1) & ~unreachable
    bad = np.where(~ok)[0]
    return int(bad[0]) if len(bad) else None


def matched_fir_delays(program: Program, machine: Machine, min_delay: float = 0.0) -> tuple[float, float]:
    """FIR delays matched to a program and machine (``fir: auto``), s.

    T1 = F / A and T2 = A / J: a rest-to-rest move at the feed F (the length-weighted median of
    the program's G1 feeds, mm/s) then just reaches the acceleration A and jerk J of the
    tightest linear joint, its peaks being F / T1 and F / (T1 T2). Both are at least
    ``min_delay`` (the machine's smoothing need) and two servo periods; the tolerance timing
    (Eqs. 9, 12-13) then uses these delays. Moves the delays do not suit are slowed by the
    feed scaling.
    """
    linear = [lim for j, lim in zip(machine.joints, machine.limits) if not j.is_rotary]
    accel = min(lim.acceleration for lim in linear)
    jerk = min(lim.jerk for lim in linear)
    lengths = np.linalg.norm(np.diff(program.tip, axis=0), axis=1)
    fed = np.isfinite(program.feed) & ~program.rapid & (lengths > 0)
    if fed.any():
        order = np.argsort(program.feed[fed])
        cumulative = np.cumsum(lengths[fed][order])
        feed = float(program.feed[fed][order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])
    else:
        feed = min(lim.velocity for lim in linear)
    floor = max(min_delay, 2.0 / machine.controller.servo_rate)
    return max(feed / accel, floor), max(accel / jerk, floor)


def waypoints_pq(program: Program, tool_offset: float) -> np.ndarray:
    """(W, 6) waypoints: tool tip P and Q = P + H O, Eq. (8)."""
    return np.hstack([program.tip, program.tip + tool_offset * program.axis])


def programmed_pulses(program: Program, machine: Machine, waypoints: np.ndarray) -> np.ndarray:
    """Pulse duration Tv = L / F of each move at the programmed feed (s).

    L is the tool-tip length, or the Q-path length for a move that only turns the tool axis;
    G93 moves take their programmed time; rapids start at 10x the fastest linear joint and are
    brought down by the joint limits.
    """
    disp = np.diff(waypoints, axis=0)
    lp = np.linalg.norm(disp[:, :3], axis=1)
    lq = np.linalg.norm(disp[:, 3:], axis=1)
    length = np.where(lp > _TINY, lp, lq)
    rapid_feed = 10.0 * max(lim.velocity for j, lim in zip(machine.joints, machine.limits) if not j.is_rotary)
    feed = np.where(program.rapid, rapid_feed, program.feed)
    pulse = np.where(np.isfinite(program.duration), program.duration, length / feed)
    return np.maximum(pulse, _TINY)


@dataclass(frozen=True)
class WindowPlan:
    """A window's plan (global times), its samples from the first tick it needs, and what it took:
    the measured errors of each sample (mm, rad) and the move ``nearest`` it (window index);
    ``exact_stop_delay`` the filter delay Td (s) of each new move in the exact-stop plan;
    ``dwell`` (K) s after each move: the program's and the turns at rest on a pole
    (:mod:`fircnc.pole_turns`)."""

    plan: Plan
    trajectory: Trajectory
    feed_scale: np.ndarray
    position_tolerance: np.ndarray
    orientation_tolerance: np.ndarray
    passes: int
    exact_stop_pulse: np.ndarray
    tip_error: np.ndarray = field(repr=False)
    axis_error: np.ndarray = field(repr=False)
    nearest: np.ndarray = field(repr=False)
    exact_stop_delay: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    dwell: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)




def plan_window(program: Program, machine: Machine, options: PlanOptions, fixed: FixedPrefix | None = None,
                progress: Callable[[str, int, int], None] | None = None,
                start_joints: np.ndarray | None = None, ends_program: bool = True,
                shrinkable: bool = False, lookahead: tuple[np.ndarray, np.ndarray] | None = None) -> WindowPlan:
    """Plan consecutive moves (a whole program, or one window of it after ``fixed``).

    The window ends at rest on its last waypoint (the program's end if ``ends_program``). Without ``fixed`` the joint solution starts
    nearest ``start_joints`` (mm, rad). ``lookahead``: the tool path after the window (tips and
    axes, (M, 3) each), for which its samples choose their solution too (see :class:`Window`).
    Raises FircncError for bad input; with ``shrinkable``,
    :class:`WindowTooLong` where its plan would last over ``options.window_samples`` ticks.
    ``progress(stage, step, of)`` is called once per pass when given.

    The free rotary axis turns at rest on a pole waypoint where its estimate says that beats
    slowing the moves (:func:`~fircnc.pole_turns.pole_turn_costs`); where the feed scaling
    then collapses (a :class:`FeedCollapse`, a :class:`StuckSeam`, or a repair that does not
    converge, :class:`RepairExhausted`), the window is planned
    again with a turn at rest wherever the turn does not fit the path inside the cone.
    """
    if len(options.fir_delays) < 2:
        raise ValueError(f"the FIR chain {ONE_FILTER}")
    bad = _first_unreachable(machine, program)
    if bad is not None:
        raise FircncError(f"tool axis {np.round(program.axis[bad], 4).tolist()} is outside the reach "
                          f"of the rotary axes within their ranges", program.source, int(program.lines[bad]))
    args = (machine, options, fixed, progress, start_joints, ends_program, shrinkable, lookahead)
    if not options.pole_turns:
        try:
            return _plan_window(program, *args)
        except RepairExhausted as exc:
            return _stopped_at_corners(exc)
    frozen = 0 if fixed is None else len(fixed.pulse)
    turns = pole_turn_costs(program, machine, window_cone(program, options), options.tool_offset,
                            free_from=max(frozen - 1, 0), start=start_joints if fixed is None else None,
                            after=None if fixed is None else fixed.history[-1], lookahead=lookahead)
    delay = FirChain(options.fir_delays).total_delay
    estimated = turns.dwells(delay, TURN_GAIN)
    every = turns.dwells(delay, 0.0)
    # every turn at rest; then those turns longer: the bridge turns the free axis over a
    # dwell in its own shape, not the estimate's quintic, and a joint over its limit while
    # no move is under way is out of the repair's reach (a random mixed-bc program's X, 0.5 %
    # over during a 9 s turn, took 60 passes)
    tries = [estimated] + ([every] if not np.array_equal(every, estimated) else []) + \
        [every * factor for factor in DWELL_STRETCH if every.any()]
    failures = (FeedCollapse, StuckSeam, RepairExhausted)
    # a quick look at the estimate and at every turn at rest, each given up where a move's
    # ratio does not answer its feed (a random trunnion-bc-offset window slowed a move 60,000x
    # in 66 s of sampling before every turn at rest planned it in 0.3 s); then each try as
    # patient as the limits need, but those that failed otherwise (the same run again); a try
    # with more turns at rest after it gives up where a move crawls (FeedCrawl) near a waypoint
    # only those turn on: they are planned first, and the crawl only where none plans
    def crawl(k: int) -> np.ndarray | None:
        """Mask of the moves near the waypoints that the next try turns on at rest and try k does not."""
        return dilate(tries[k + 1] > tries[k], CRAWL_REACH) if k + 1 < len(tries) else None

    failed: dict[int, FircncError] = {}
    for k in range(min(len(tries), 2)):
        try:
            return _plan_window(_with_dwells(program, tries[k]), *args, patient=False, crawl_moves=crawl(k))
        except failures as exc:
            if not isinstance(exc, FeedUnanswered):
                failed[k] = exc
    for k, dwell in enumerate(tries):
        if k not in failed:
            try:
                return _plan_window(_with_dwells(program, dwell), *args, crawl_moves=crawl(k))
            except failures as exc:
                failed[k] = exc
    for k in [k for k, exc in failed.items() if isinstance(exc, FeedCrawl)]:
        try:
            return _plan_window(_with_dwells(program, tries[k]), *args)
        except failures as exc:
            failed[k] = exc
    # where the estimate's repair did not converge: its plan stopping at every new corner instead
    # (after the other tries, whose turns at rest may keep the blends)
    if isinstance(failed[0], RepairExhausted):
        return _stopped_at_corners(failed[0])
    raise failed[0]


def _stopped_at_corners(exc: RepairExhausted) -> WindowPlan:
    """The plan of ``exc``'s window stopping at every new corner, or ``exc`` raised."""
    plan = exc.stop_at_corners()
    if plan is None:
        raise exc
    return plan


def window_cone(program: Program, options: PlanOptions) -> float:
    """The singular cone (rad) of the window, from the orientation tolerances in force."""
    return options.cone(np.append(np.where(np.isnan(program.orientation_tolerance), options.orientation_tolerance,
                                           program.orientation_tolerance), options.orientation_tolerance))


def _with_dwells(program: Program, dwell: np.ndarray) -> Program:
    """The program with an exact stop and ``dwell`` (s, per move) after each move where the free
    axis turns at rest on a pole (:mod:`fircnc.pole_turns`)."""
    if not dwell.any():
        return program
    return replace(program, exact_stop=program.exact_stop | (dwell > 0), dwell=program.dwell + dwell)


def _plan_window(program: Program, machine: Machine, options: PlanOptions, fixed: FixedPrefix | None,
                 progress: Callable[[str, int, int], None] | None, start_joints: np.ndarray | None,
                 ends_program: bool, shrinkable: bool, lookahead: tuple[np.ndarray, np.ndarray] | None = None,
                 patient: bool = True, crawl_moves: np.ndarray | None = None) -> WindowPlan:
    """:func:`plan_window` on a program whose pole turns are set (``patient``, ``crawl_moves``:
    see :class:`Window`). Where the repair does not converge, :class:`RepairExhausted` carries
    the exact stop at every new corner (``stop_at_corners``)."""
    fir = FirChain(options.fir_delays)
    rate = options.servo_rate
    moves = program.move_count
    frozen = 0 if fixed is None else len(fixed.pulse)
    cone = window_cone(program, options)
    way = waypoints_pq(program, options.tool_offset)
    free_move = np.arange(moves) >= frozen
    free_corner = np.arange(moves - 1) >= frozen - 1
    origin = 0.0 if fixed is None else fixed.origin
    history = None if fixed is None else fixed.history
    first_tick = 0 if fixed is None else first_tick_at(fixed.check_from, rate) - len(history)
    pos_tol = np.where(np.isnan(program.position_tolerance), options.position_tolerance, program.position_tolerance)
    ori_tol = np.where(np.isnan(program.orientation_tolerance), options.orientation_tolerance, program.orientation_tolerance)
    stop_at = program.exact_stop.copy()
    stop_at[-1] = True
    corner_pos = np.where(stop_at[:-1], 0.0, pos_tol[:-1])
    corner_ori = np.where(stop_at[:-1], 0.0, ori_tol[:-1])
    base_pulse = programmed_pulses(program, machine, way)
    scale = np.ones(moves)
    if fixed is not None:
        scale[:frozen] = fixed.scale
    win = Window(program, machine, options, fir, way, base_pulse, fixed, free_move, cone,
                 min_delay=max(machine.controller.fir_min_delay, 2.0 / rate), shrinkable=shrinkable,
                 patient=patient, crawl_moves=crawl_moves, lookahead=lookahead)
    # a move with exact stops on both sides (G61, G9, zero tolerance; the program's start, and
    # its end where this window reaches it) runs on its own filters: nothing blends with it
    stop_before = np.concatenate([[fixed is None], (corner_pos <= 0) | (corner_ori <= 0)])
    stop_after = np.concatenate([(corner_pos <= 0) | (corner_ori <= 0), [ends_program]])
    rest_moves = stop_before & stop_after
    near = start_joints if history is None else history[-1]
    exact_stop = exact_stop_scale(win, scale, near, progress)
    with_own = options.own_filters and fir.order == 2  # own filters are chosen as two boxes
    if with_own and (rest_moves & free_move).any():
        exact_stop = with_own_filters(exact_stop, rest_moves & free_move, near, progress)
    win, scale = exact_stop.window, exact_stop.scale.copy()
    exact_stop_full = win.pulses(scale)
    exact_stop_pulse = exact_stop_full[free_move]
    exact_stop_feed = scale.copy()

    # Corners timed on the scaled feeds, then measured and repaired locally: a sample out of
    # tolerance or over a limit while a corner is blended shortens that corner's overlap (towards
    # the exact stop, which the feed scaling made feasible); one over a limit on a lone move slows it.
    run = _Blending(win, corner_pos, corner_ori, pos_tol[:-1], ori_tol[:-1], repair.corner_turns(program.tip),
                    free_corner, origin, first_tick, history, start_joints)
    shrink = np.ones(moves - 1)
    passes = 0
    timed_pulse, timed = np.full(moves, np.nan), np.zeros(moves - 1)
    if fixed is not None:
        timed[:frozen - 1] = fixed.overlap
    # blended moves share the filters' time: acceleration and jerk follow the feed linearly
    # (Eq. 15) until the observed answer of each move says otherwise
    repair_order, slowed = np.ones((moves, 3)), None
    over_at = np.zeros(moves)  # the largest scale at which each move was cut for a limit
    measured = checked = None
    # corners shortened for a joint limit alone in the last pass, the worst ratio near each then,
    # the factor; and those where that made the limits worse (stiff: repaired by feed from then on)
    limit_shrunk, near_worst, last_factor = np.zeros(moves - 1, dtype=bool), None, np.ones(moves - 1)
    stiff = np.zeros(moves - 1, dtype=bool)
    joint_smooth = repair.joint_smooth_corners(exact_stop.start_joints, machine)
    def finish(measured: Measured, scale: np.ndarray) -> WindowPlan:
        """The window's plan of the measurement ``measured`` at feed scale ``scale``."""
        _check_ranges(machine, measured.trajectory, measured.plan, program)
        exact_stop_delay = win.total_delay(exact_stop_full)[free_move]
        return WindowPlan(measured.plan, measured.trajectory, scale, pos_tol, ori_tol, passes, exact_stop_pulse,
                          measured.tip_err, measured.axis_err, measured.nearest, exact_stop_delay, program.dwell)

    for passes in range(1, options.max_passes + 1):
        if progress:
            progress("blending", passes, options.max_passes)
        pulse = win.pulses(scale)
        timed, timed_pulse = run.retime(pulse, timed, timed_pulse), pulse  # only corners whose moves changed feed
        overlap = run.overlap(timed, shrink)
        measured = run.measure(pulse, overlap, scale, measured)
        if not options.repair:
            break
        # early passes shrink only the sharpest corners near a sample out of tolerance, later all;
        # and only early passes lower the feed for one on a curve: where a window's first moves
        # blend with committed ones that pull the path off, slowing them need not help
        early = passes <= options.max_passes // 4
        checked = run.check(measured, sharpest_only=early, feed_allowed=early)
        ratios, first, stop = checked.ratios, measured.first, measured.stop
        corner_shrink = np.where(free_corner, checked.corner_shrink, 1.0)
        worst_near = repair.near_worst(ratios, first, stop, moves)
        if near_worst is not None:
            worse = limit_shrunk & joint_smooth & (near_worst <= repair.STIFF_FROM) \
                & (worst_near > repair.STIFF_RISE * np.maximum(near_worst, 1.0))
            if worse.any():  # undo those shorter blends: the feed repairs what they did not
                stiff |= worse
                undo = worse & (last_factor > 0.0)  # (an exact stop set in a late pass stays)
                shrink = np.where(undo, shrink / np.where(undo, last_factor, 1.0), shrink)
                overlap = run.overlap(timed, shrink)
                measured = run.measure(pulse, overlap, scale, measured)
                checked = run.check(measured, sharpest_only=early, feed_allowed=early)
                ratios, first, stop = checked.ratios, measured.first, measured.stop
                corner_shrink = np.where(free_corner, checked.corner_shrink, 1.0)
                worst_near = repair.near_worst(ratios, first, stop, moves)
        limit_shrink, stuck = repair.limit_shrink(ratios, first, stop, np.where(free_move, pulse, np.inf),
                                                  np.where(free_corner, overlap, 0.0),
                                                  np.where(free_corner, shrink, 0.0), repair_order.min(axis=1), stiff)
        limit_shrink = np.where(free_corner, limit_shrink, 1.0)
        over = move_limit_ratios(ratios * stuck[:, None], first, stop, moves)
        over[~free_move] = 0.0
        if slowed is not None:  # learn how each slowed move's ratios answered its feed cut
            learn = (slowed[1] > 1.0)[:, None] & (over > 0)
            repair_order = np.where(learn, observed_order(slowed[0], over, slowed[1], 0.5, repair_order),
                                    repair_order)
        alpha = np.maximum(feed_scale_step(over, repair_order, min_step=1.003), checked.tolerance_step)
        if checked.settled:
            break
        if fixed is not None and shrink[frozen - 1] == 0.0:
            committed = int(np.count_nonzero(stop <= frozen))  # (a first stretch: stop never falls)
            if ratios[:committed].max(initial=0.0) > 1.0 - LIMIT_MARGIN:  # name the joint from its series
                series = leading_limit_ratios(machine, measured.trajectory.joints, rate, committed)
                _raise_at_a_stuck_seam(series, np.ones(committed, dtype=bool), program, machine,
                                       int(program.move_lines[frozen]))
        if (alpha <= 1.0).all() and (corner_shrink >= 1.0).all() and (limit_shrink >= 1.0).all():
            # out of bounds where only committed moves are under way (a window seam): stop at
            # the seam, after which the committed motion ends as the last window measured it
            if fixed is None or shrink[frozen - 1] == 0.0:
                raise StuckSeam("the planner cannot meet the tolerances and limits at a planning-window seam "
                                  "(try a larger --window)", program.source, int(program.move_lines[frozen]))
            corner_shrink[frozen - 1] = 0.0
        slowed = (over, alpha)
        over_at = np.where(alpha > 1.0, np.maximum(over_at, scale), over_at)
        scale *= alpha
        factor = np.minimum(corner_shrink, limit_shrink)
        if passes > options.max_passes // 2:
            factor = np.where(factor < 1.0, 0.0, 1.0)  # late passes: exact stop where still out of bounds
        limit_shrunk = (limit_shrink < 1.0) & (corner_shrink >= 1.0)
        near_worst, last_factor = worst_near, factor
        shrink *= factor
    else:
        # not converged (a tiny move's jerk, set by the filters whatever its feed, beside a blend
        # that the feed repair slows in vain): the caller may stop at every new corner on the
        # rest-to-rest feeds, measured feasible, each move over a limit there stretched, where
        # that keeps every bound
        def stop_at_corners() -> WindowPlan | None:
            try:
                stopped = _measured_exact_stop(run, exact_stop_feed, STOP_TRIES, scale, timed, np.inf)
            except WindowTooLong:
                return None
            return None if stopped is None else finish(*stopped)

        exhausted = RepairExhausted(f"the planner did not meet the tolerances and limits in {options.max_passes} "
                                    f"passes", program.source, int(program.move_lines[frozen]))
        exhausted.stop_at_corners = stop_at_corners
        raise exhausted
    if options.repair and moves > frozen:
        if options.refine:
            checked, scale, timed, tries = _speed_up(run, checked, scale, timed, timed_pulse, shrink, over_at,
                                                     repair_order)
            passes += tries
        # never slower than the exact stop: where the repairs cost more than the blends gain,
        # stop at every new corner (the rest-to-rest feeds were measured feasible), if it measures so
        own_stop = free_move & ((np.arange(moves) < moves - 1) | ends_program)
        measured, scale = _no_slower_than_exact_stops(run, checked.measured, scale, timed, exact_stop,
                                                      own_stop if with_own else None, rest_moves, near, progress)
    return finish(measured, scale)


def _no_slower_than_exact_stops(run: "_Blending", measured: Measured, scale: np.ndarray, timed: np.ndarray,
                                exact_stop: ExactStop, own_stop: np.ndarray | None, rest_moves: np.ndarray,
                                near: np.ndarray | None,
                                progress: Callable[[str, int, int], None] | None) -> tuple[Measured, np.ndarray]:
    """The blended plan ``measured`` (at feed scale ``scale``, overlaps ``timed`` s) or, where it
    measures faster within every bound, the exact stop at every new corner on the rest-to-rest
    feeds of ``exact_stop``; first, where their model says it may pay, with every move of the
    mask ``own_stop`` (None: own filters off) on its own filters (not only the ``rest_moves``,
    which have theirs already). Returns the measurement kept and its scale."""
    win, free_corner = exact_stop.window, run.free_corner
    exact_stop_full = win.pulses(exact_stop.scale)
    stopped_wins = [(win, exact_stop.scale, 1)]
    if own_stop is not None and (own_stop & ~rest_moves).any():
        stopped = win.make_plan(exact_stop_full, np.where(free_corner, 0.0, timed), run.origin)
        share, widths = own_filters(win, exact_stop.ratio, exact_stop_full, stopped.move_delays,
                                    np.where(own_stop)[0])
        estimate = stopped.duration - float((stopped.pulse + stopped.total_delay)[own_stop].sum()) \
            + float((widths * (1.0 + share.sum(axis=1))).sum())
        if estimate < OWN_STOP_MARGIN * measured.plan.duration:
            # a heavily slowed move's own filters can overshoot by far: give up beyond a few blends
            own = with_own_filters(exact_stop, own_stop, near, progress, OWN_STOP_GIVE_UP * measured.plan.duration)
            stopped_wins.insert(0, (own.window, own.scale, STOP_TRIES))
    for stop_win, stop_scale, tries in stopped_wins:
        try:
            accepted = _measured_exact_stop(replace(run, win=stop_win), stop_scale, tries, scale, timed,
                                            measured.plan.duration)
        except WindowTooLong:  # over the sample budget, so slower than the blends measured within it
            accepted = None
        if accepted is not None:
            return accepted
    return measured, scale


def _raise_at_a_stuck_seam(ratios: np.ndarray, committed_only: np.ndarray, program: Program, machine: Machine,
                           line: int) -> None:
    """With the seam already an exact stop, a sample over a limit where only committed moves
    are under way cannot be repaired in this window (its joints continue the last window's:
    a limited rotary axis that must change solution, say): a one-line error, not 60 passes."""
    worst = max_rows(ratios)
    bad = committed_only & (worst > 1.0 - LIMIT_MARGIN)
    if not bad.any():
        return
    sample = int(np.argmax(np.where(bad, worst, 0.0)))
    order, joint = np.unravel_index(int(np.argmax(ratios[sample])), ratios[sample].shape)
    what = ("velocity", "acceleration", "jerk")[int(order)]
    raise StuckSeam(f"joint {machine.joints[int(joint)].name} cannot continue the last planning window's motion "
                      f"within its limits ({what} x{worst[sample]:.3g}; try a larger --window)", program.source, line)


@dataclass(frozen=True)
class _Checked:
    """A measured plan against the window's bounds: per-sample worst joint limit ratios ``ratios``
    (N, 3: velocity, acceleration, jerk of the worst joint), the overlap factor ``corner_shrink`` (K-1) of the corners blended at a
    sample out of tolerance, the feed step ``tolerance_step`` (K, >= 1) of the moves under way
    at one repaired by a lower feed instead (:func:`~fircnc.repair.tolerance_shrink`), the worst error over its
    tolerance ``tolerance_excess`` (> 1: out) and each move's worst velocity, acceleration and
    jerk ratios while under way ``over`` (K, 3)."""

    measured: Measured
    ratios: np.ndarray
    corner_shrink: np.ndarray
    tolerance_step: np.ndarray
    tolerance_excess: float
    over: np.ndarray
    range_excess: float = 0.0
    range_stuck: bool = False

    @property
    def within(self) -> bool:
        """Every sample within the tolerances, (by the margin) within the joint limits and within
        the joint ranges."""
        return self._within_tolerances_and_limits and self.range_excess <= RANGE_SLACK

    @property
    def settled(self) -> bool:
        """Nothing left for the repair: within every bound, or past a range end only where no
        blend is left to shorten (named by :func:`_check_ranges`)."""
        return self._within_tolerances_and_limits and (self.range_excess <= RANGE_SLACK or self.range_stuck)

    @property
    def _within_tolerances_and_limits(self) -> bool:
        return self.tolerance_excess <= 1.0 and self.ratios.max() <= 1.0 - LIMIT_MARGIN


@dataclass(frozen=True)
class _Blending:
    """The measuring steps of one window's blending, speed-up trials and exact-stop fallback:
    the window, the corners' tolerances (mm, rad; 0 at an exact stop), the path's tolerances
    at each corner (mm, rad; as programmed, see :func:`~fircnc.repair.tolerance_shrink`) and which corners are
    free, the plan's start ``origin`` (s) and the sampling's first tick, committed joints and
    start joints (see :meth:`Window.measure`)."""

    win: Window
    corner_pos: np.ndarray
    corner_ori: np.ndarray
    path_pos: np.ndarray
    path_ori: np.ndarray
    corner_turn: np.ndarray
    free_corner: np.ndarray
    origin: float
    first_tick: int
    history: np.ndarray | None
    start_joints: np.ndarray | None

    def retime(self, pulse: np.ndarray, timed: np.ndarray, timed_pulse: np.ndarray) -> np.ndarray:
        """Overlaps ``timed`` (K-1, s), taken at pulses ``timed_pulse`` (s), with every free
        corner next to a move whose pulse is now ``pulse`` timed again (Eqs. 9, 12-13, or the
        contour root find)."""
        redo = np.where(_corners_of(pulse != timed_pulse) & self.free_corner)[0]
        if not len(redo):
            return timed
        win = self.win
        out = timed.copy()
        rapid_fir = win.rapid_fir()
        rapids = win.rapid_moves() if rapid_fir is not None else np.zeros(len(pulse), dtype=bool)
        between = rapids[redo] & rapids[redo + 1]  # a corner between two rapids that blend: on their filters
        for corners, fir in ((redo[~between], win.fir), (redo[between], rapid_fir)):
            if len(corners):
                out[corners] = corner_overlaps(win.way, pulse, win.program.axis, self.corner_pos, self.corner_ori,
                                               win.options, fir, corners)
        return out

    def overlap(self, timed: np.ndarray, shrink: np.ndarray) -> np.ndarray:
        """(K-1) overlaps, s: the timed ones ``timed`` times the repair's factor ``shrink`` at
        the free corners; committed corners keep theirs."""
        return np.where(self.free_corner, timed * shrink, timed)

    def measure(self, pulse: np.ndarray, overlap: np.ndarray, scale: np.ndarray,
                last: Measured | None = None) -> Measured:
        """The plan of pulses ``pulse`` (s) and overlaps ``overlap`` (s) at feed scale ``scale``,
        sampled and measured; where it changes few moves from ``last``, only around them
        (:func:`_few_changes`)."""
        win = self.win
        previous = last if last is not None and _few_changes(last.plan, pulse, overlap,
                                                             win.options.servo_rate) else None
        plan = win.make_plan(pulse, overlap, self.origin, None if previous is None else previous.plan)
        return win.measure(plan, scale, self.first_tick, self.history, self.start_joints, previous)

    def check(self, measured: Measured, sharpest_only: bool = False, feed_allowed: bool = True) -> _Checked:
        """``measured`` against the tolerances and the joint limits; ``sharpest_only``: a sample
        out of the position tolerance shrinks only the sharpest corners near it; not
        ``feed_allowed``: none is repaired by a lower feed (see :func:`~fircnc.repair.tolerance_shrink`)."""
        moves = self.win.program.move_count
        ratios = worst_limit_ratios(self.win.machine, measured.trajectory.joints, self.win.options.servo_rate)
        plan = measured.plan
        shrink, feed_step, excess = repair.tolerance_shrink(
            measured.tip_err, measured.axis_err, measured.first, measured.stop, self.corner_pos, self.corner_ori,
            moves, self.path_pos, self.path_ori, np.where(self.win.free_move, plan.pulse, np.inf),
            np.where(self.free_corner, plan.overlap, 0.0), self.corner_turn,
            plan.overlap / plan.total_delay[:-1], sharpest_only, feed_allowed)
        beyond, range_shrink = _range_shrink(self.win.machine, measured, np.where(self.free_corner, plan.overlap, 0.0))
        return _Checked(measured, ratios, np.minimum(shrink, range_shrink),
                        np.where(self.win.free_move, feed_step, 1.0), excess,
                        move_limit_ratios(ratios, measured.first, measured.stop, moves), beyond,
                        beyond > RANGE_SLACK and (range_shrink >= 1.0).all())


def _speed_up(run: _Blending, accepted: _Checked, scale: np.ndarray, timed: np.ndarray, timed_pulse: np.ndarray,
              shrink: np.ndarray, over_at: np.ndarray, repair_order: np.ndarray
              ) -> tuple[_Checked, np.ndarray, np.ndarray, int]:
    """Speed-up trials after the repair: (the accepted measurement, scale, overlaps, trials run).

    The repair only slows moves, by the feed's linear answer (Eq. 15) at first, and blends start
    from the rest-to-rest feeds: where that is far slower than the blended motion needs (a
    bridged free axis, whose jerk answers the feed cubed; a move stopped near a singularity),
    moves well within their limits are sped up again, half-way (log scale) to the programmed
    feed or the scale ``over_at`` last cut, but no further than their worst ratio in the accepted
    plan says (``REFINE_AIM``: the ratios of blended moves follow the feed linearly, Eq. 15; a
    chord of a rapid turn at 17 % of its limits went 33x faster at once, 2.6x over), each trial
    measured whole and kept only within every bound, the speed-ups ramped across blended corners
    (:func:`_ramped`). A sped-up move over a limit in a trial is cut as a neighbour over one is
    (Eq. 15), but at least half-way back (log scale) and never below the accepted feed; one out of
    tolerance goes back; both narrow their bracket (going back whole, the unwind's end chords
    failed trial after trial, one chord further in each time). Where the ratios allow too little
    to be worth a trial (``REFINE_GAIN``; a move's worst ratio may be its neighbour's), half-way
    as before. ``shrink`` (K-1) is
    the repair's overlap factor, ``repair_order`` (K, 3) the answer each move showed."""
    free_move = run.win.free_move
    blended = run.free_corner & (run.corner_pos > 0) & (run.corner_ori > 0)
    trial_scale, tries = None, 0
    for _ in range(REFINE_TRIES):
        plan = accepted.measured.plan
        lower = np.maximum(over_at, 1.0)
        worst = accepted.over.max(axis=1)
        room = free_move & (scale > REFINE_GAP * lower) & (worst < REFINE_BELOW)
        enough = REFINE_GAIN * (plan.duration - plan.start[0])
        if trial_scale is None:
            half_way = np.where(room, np.sqrt(scale * lower), scale)
            trial_scale = np.maximum(half_way, np.where(room, scale * worst / REFINE_AIM, scale))
            if _gain(plan, scale, trial_scale) < enough:  # too little to measure: half-way as the bracket says
                trial_scale = half_way
        if _gain(plan, scale, trial_scale) < enough:
            break
        tries += 1
        trial_scale = _ramped(scale, trial_scale, blended)
        trial_pulse = run.win.pulses(trial_scale)
        trial_timed = run.retime(trial_pulse, timed, timed_pulse)
        sped = trial_scale < scale
        try:
            trial = run.check(run.measure(trial_pulse, run.overlap(trial_timed, shrink), trial_scale, accepted.measured))
        except FircncError:  # a faster blend that leaves the rotary axes' reach: all go half-way back
            over_at, trial_scale = np.where(sped, trial_scale, over_at), None
            continue
        if trial.within and trial.measured.plan.duration < plan.duration:
            accepted, scale, timed, timed_pulse, trial_scale = trial, trial_scale, trial_timed, trial_pulse, None
            continue
        limit_bad = trial.over.max(axis=1) > 1.0 - LIMIT_MARGIN
        tolerance_bad = _moves_of(trial.corner_shrink < 1.0) | (trial.tolerance_step > 1.0)
        # a move out of tolerance that was not sped up is pulled off by sped-up ones beside it (across
        # a bridged free axis, several moves off): the nearest on each side go back
        pulled_off = tolerance_bad & ~sped
        beside = _nearest_beside(pulled_off, sped)
        if (pulled_off.any() and not beside.any()) or not (limit_bad | tolerance_bad).any():
            # out of tolerance where nothing near was sped up (or slower as a whole): all go half-way back
            over_at, trial_scale = np.where(sped, trial_scale, over_at), None
            continue
        # a sped-up move out of tolerance (or beside one) goes back, one over a limit at least
        # half-way (log scale); a neighbour just over a limit is cut a little
        back = sped & (tolerance_bad | beside)
        over_at = np.where(sped & (limit_bad | tolerance_bad), trial_scale, over_at)
        cut = limit_bad & ~back & free_move
        alpha = np.where(cut, feed_scale_step(trial.over, repair_order, min_step=1.003), 1.0)
        cut_back = np.minimum(np.maximum(trial_scale * alpha, np.sqrt(scale * trial_scale)), scale)
        trial_scale = np.where(back, scale, np.where(sped & limit_bad, cut_back, trial_scale * alpha))
    return accepted, scale, timed, tries


def _nearest_beside(moves: np.ndarray, among: np.ndarray) -> np.ndarray:
    """Mask (K) of the moves of the mask ``among`` nearest each move of the mask ``moves`` on
    either side (K each)."""
    out = np.zeros(len(among), dtype=bool)
    candidates = np.flatnonzero(among)
    if not len(candidates):
        return out
    at = np.searchsorted(candidates, np.flatnonzero(moves))
    out[candidates[np.clip(at, 0, len(candidates) - 1)]] = True  # the nearest after (or the last)
    out[candidates[np.clip(at - 1, 0, len(candidates) - 1)]] = True  # the nearest before (or the first)
    return out


def _ramped(scale: np.ndarray, trial_scale: np.ndarray, blended: np.ndarray) -> np.ndarray:
    """``trial_scale`` (K) with each move's speed-up over ``scale`` (K) at most ``REFINE_RAMP``
    times its neighbour's across a blended corner (``blended``, K-1; a move not sped up counts as
    1), forwards and then backwards: blended moves' feeds step up in a ramp. A move sped up by
    3.2x beside one at its limits leaves a velocity step between them that the filters turn into
    a jerk 2.3x over (the chords of a 360 deg unwind: every trial then failed where the sweep
    starts, one chord further in at each try, and the circles blended with it ran at 1/2.3 of
    their feed)."""
    asked = np.log(scale / trial_scale)
    step = float(np.log(REFINE_RAMP))
    chain = np.concatenate([[0], np.cumsum(~blended)])  # moves joined by blended corners share a chain
    bound = 4.0 * step * len(asked) + 1e3  # above any in-chain value: a later chain's offset dominates

    def forwards(gain: np.ndarray, chain_of: np.ndarray) -> np.ndarray:
        # a_k = max(gain'_k, 0) = min over j <= k in the chain of max(gain_j, 0) + step (k - j)
        k = np.arange(len(gain))
        offset = chain_of * bound
        reach = np.minimum.accumulate(np.maximum(gain, 0.0) - step * k - offset) + step * k + offset
        before = np.concatenate([[np.inf], reach[:-1] + step])
        before[1:][chain_of[1:] != chain_of[:-1]] = np.inf
        return np.minimum(gain, before)

    gain = forwards(asked, chain)
    gain = forwards(gain[::-1], chain[-1] - chain[::-1])[::-1]
    return np.where(gain < asked, scale * np.exp(-gain), trial_scale)


def _gain(plan: Plan, scale: np.ndarray, trial_scale: np.ndarray) -> float:
    """About how much shorter (s) ``plan`` at feed scales ``scale`` runs at ``trial_scale``."""
    return float((plan.pulse * (1.0 - trial_scale / scale)).sum())


def _measured_exact_stop(run: _Blending, stop_scale: np.ndarray, tries: int, scale: np.ndarray, timed: np.ndarray,
                         duration: float) -> tuple[Measured, np.ndarray] | None:
    """The exact stop at every free corner on ``run.win`` at feed scale ``stop_scale`` (committed
    moves keep ``scale`` and overlaps ``timed``), measured in sequence: (the measurement, its
    scale) if shorter than ``duration`` (s) and within every bound, else None. Moves over a
    limit there (a bridged free axis, ticks falling differently) are stretched in time,
    Eq. (14) (with the exponent each has shown after its first stretch; one whose ratios did
    not fall, quantised by the ticks of a bridged run, by at least two ticks), and measured
    again: ``tries`` in all."""
    win = run.win
    moves, rate = win.program.move_count, win.options.servo_rate
    order, last = np.broadcast_to(TIME_SCALING_ORDER, (moves, 3)), None
    for _ in range(tries):
        stop_scale = np.where(win.free_move, stop_scale, scale)
        pulse = win.pulses(stop_scale)
        stopped = win.make_plan(pulse, np.where(run.free_corner, 0.0, timed), run.origin)
        if stopped.duration >= duration - 1e-9:
            return None
        checked = run.check(win.measure(stopped, scale, run.first_tick, run.history, run.start_joints))
        if checked.within:
            return checked.measured, stop_scale
        over = checked.over
        if last is not None:  # how each stretched move's ratios answered (a bridged free axis: slower)
            learn = (last[1] > 1.0)[:, None] & (over > 0)
            order = np.where(learn, observed_order(last[0], over, last[1], 0.5, order), order)
        alpha = np.where(win.free_move, feed_scale_step(over, order, min_step=1.001), 1.0)
        if last is not None:  # a ratio that did not fall is quantised by the ticks: two ticks at least
            stalled = (alpha > 1.0) & (over.max(axis=1) >= last[0].max(axis=1) * (1.0 - 1e-6))
            alpha = np.where(stalled, np.maximum(alpha, 1.0 + 2.0 / (rate * np.maximum(pulse, 1e-9))), alpha)
        last = (over, alpha)
        stop_scale = stop_scale * alpha
    return None


INCREMENTAL_SHARE = 0.4  # a pass changing at most this share of the moves re-measures only around them


def _few_changes(plan: Plan, pulse: np.ndarray, overlap: np.ndarray, rate: float) -> bool:
    """Whether pulses ``pulse`` and overlaps ``overlap`` (s) change few enough of ``plan``'s moves
    (a new pulse, or a corner's overlap by more than a tick at ``rate`` Hz: the tick a changed
    gap may have grown by, see :meth:`Window.make_plan`) to re-measure only around them."""
    if len(plan.pulse) != len(pulse) or len(pulse) < 2:
        return False
    changed = (plan.pulse != pulse) | _moves_of(np.abs(plan.overlap - overlap) > 1.0 / rate)
    return bool(changed.mean() <= INCREMENTAL_SHARE)


def _corners_of(moves: np.ndarray) -> np.ndarray:
    """Mask (K - 1) of the corners next to a move in the mask ``moves`` (K)."""
    return moves[:-1] | moves[1:]


def _moves_of(corners: np.ndarray) -> np.ndarray:
    """Mask (K) of the moves next to a corner in the mask ``corners`` (K - 1)."""
    out = np.zeros(len(corners) + 1, dtype=bool)
    out[:-1] |= corners
    out[1:] |= corners
    return out


def _check_ranges(machine: Machine, traj: Trajectory, plan: Plan, program: Program) -> None:
    """Refuse a trajectory on which a joint leaves its range, naming the move's program line."""
    low, high = machine.ranges()
    past = machine.past_range(traj.joints)
    out = past > RANGE_SLACK
    if not out.any():
        return
    j = int(np.argwhere(out)[0][1])  # the first joint out, named at its farthest sample (not the first)
    i = int(np.argmax(past[:, j]))
    first, stop = active_range(plan, traj.t[i:i + 1])
    move = int(min(max(stop[0] - 1, 0), len(plan.lines) - 1))
    joint = machine.joints[j]
    value = traj.joints[i, j] * joint.user_scale
    bound = (low[j] if traj.joints[i, j] < low[j] else high[j]) * joint.user_scale
    # a rotary joint a whole turn away from its range: wound round, not at the end of its reach
    turns = np.round((traj.joints[i, j] - 0.5 * (low[j] + high[j])) / TWO_PI)
    wound = joint.is_rotary and low[j] <= traj.joints[i, j] - turns * TWO_PI <= high[j] and turns != 0
    raise FircncError(f"joint {joint.name} leaves its range at t = {traj.t[i]:.3f} s: {value:.4f} {joint.unit} "
                      f"beyond {bound:g} {joint.unit}" + (
                          ": the tool vectors wind it round further than its range, each move the short way "
                          "(fircnc unwinds it only at a rapid between cuts, turning in place, tilted off the "
                          "singularity where the rapid is on it; a program in rotary angles follows its own "
                          "unwinds)" if wound else ""),
                      program.source, int(plan.lines[move]))


def _range_shrink(machine: Machine, measured: Measured, overlap: np.ndarray) -> tuple[float, np.ndarray]:
    """The farthest any joint of ``measured`` passes its range end (rad or mm; <= 0: none), and
    the factor (K-1, ``RANGE_SHRINK`` or 1) for the overlap of every corner with an overlap in
    ``overlap`` (s, K-1; 0 where stopped or committed) blended at a sample past a range end: a
    blend cuts the corner of the tool axis's path, which on a cone wider than 90 deg (a limited
    axis programmed at its range end while the other turns) takes the axis outwards."""
    beyond = max_last(machine.past_range(measured.trajectory.joints))
    factor = np.ones(len(overlap))
    out = beyond > RANGE_SLACK
    if not out.any() or not len(overlap):
        return float(beyond.max(initial=-np.inf)), factor
    c_lo, c_hi = repair.near_corners(measured.first[out], measured.stop[out], len(overlap) + 1)
    blended = c_hi > c_lo
    if blended.any():
        _, corner, _ = repair.ranges_to_pairs(c_lo[blended], c_hi[blended])
        corner = corner[overlap[corner] > 0.0]
        factor[corner] = RANGE_SHRINK
    return float(beyond.max()), factor
