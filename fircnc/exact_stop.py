"""The exact-stop feed scaling of a window (Eqs. 14-15 iterated on measured peaks): the feed
scale per move at which each move, from rest to rest, meets the joint limits, the bound every
blended plan of the window starts from and falls back to; and own filters for moves with exact
stops on both sides. Units: mm, s, rad. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from fircnc.errors import FircncError
from fircnc.feed_scaling import (LIMIT_MARGIN, box_products, move_limit_ratios, near_groups, rest_to_rest_ratios,
                                 rest_to_rest_step, sampled_rest_to_rest_ratios, sequence_ratios)
from fircnc.fir import rest_to_rest_widths
from fircnc.kinematics import UnreachableError
from fircnc.measure import worst_limit_ratios
from fircnc.move_peaks import JointPolynomials, joint_polynomials, polynomial_peaks
from fircnc.trajectory import Plan, active_range, dilate
from fircnc.window import (CRAWL_SCALE, CRAWL_TICKS, PLATEAU_FALL, UNANSWERED, FeedCrawl, FeedUnanswered, Window,
                           leaves_reach)

FEED_STEPS, BISECT_STEPS = 80, 30  # exact-stop feed scaling: steps in all, and those that may speed up
CLOSE_ENOUGH = 0.97  # a move measured feasible at this share of its limits is not sped up further
BRACKET_WIDTH = 1.03  # nor one whose scale is known this closely (fastest over vs slowest within)
EXACT_STOP_AIM = 0.999  # a rest-to-rest move over a limit is slowed to this ratio: finite differences
# at the servo rate depend on where the ticks fall on the pulses, which shifts with earlier moves' feeds
SEQUENCE_AIM = 0.995  # the aim of a move once measured over in sequence though within on its own
STALL_STEP = 1.05  # the largest step of a move whose ratios do not answer its slow-downs
STALLS_ALONE = 2  # exact-stop steps a move near a singularity measured alone may not answer: then in sequence
STALLS_OVER = 2.0  # (those steps count where its worst ratio is over this)
WEAK_FROM = 10  # exact-stop steps after which a move whose ratios answer weakly takes the step they ask for
LARGEST_STEP = 8.0  # the largest slow-down of one exact-stop step: a few steps reach any feed
SHAPE_STEPS = 8  # exact-stop steps in which a rest-to-rest move's own filters are chosen again

@dataclass(frozen=True)
class ExactStop:
    """Where :func:`exact_stop_scale` ended: feed ``scale`` (K) and ``window`` (own filter
    shares), each move's last measured ``ratio`` (K, 3), the joints where it starts and the
    joint polynomials q(s) of its moves (:mod:`fircnc.move_peaks`)."""

    scale: np.ndarray
    window: Window
    ratio: np.ndarray
    start_joints: np.ndarray
    polynomials: JointPolynomials | None = None

    @property
    def move_time(self) -> np.ndarray:
        """(K) pulse plus filter delays of each move, s: its share of the exact-stop cycle."""
        pulse = self.window.pulses(self.scale)
        return pulse + self.window.total_delay(pulse)


def own_filters(win: Window, ratio: np.ndarray, pulse: np.ndarray, delays: np.ndarray,
                moves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Filter shares (len(moves), n) and pulses (s) of the listed rest-to-rest moves, measured
    at ``ratio`` (K, 3) with pulses ``pulse`` (K, s) and filters ``delays`` (K, n, s): the
    shortest box chain of :func:`~fircnc.fir.rest_to_rest_widths` for the limits those ratios
    imply (the model of :func:`rest_to_rest_step`), its peak tool-tip speed L / w1 within the
    programmed feed. Curved joint motion answers the model only roughly; chosen again on each
    measurement, the shape settles where the measured peaks meet the limits."""
    products = box_products(pulse[moves], delays[moves])
    goal = EXACT_STOP_AIM * (1.0 - 2 * LIMIT_MARGIN)
    need = ratio[moves] * products / goal
    need[:, 0] = np.maximum(need[:, 0], win.base_pulse[moves])  # L / w1 <= F
    best = rest_to_rest_widths(need[:, 0], need[:, 1], need[:, 2])
    return best[:, 1:] / best[:, :1], best[:, 0]


def _closed_form_exact_stop(win: Window, plan: Plan, poly: JointPolynomials) -> tuple[np.ndarray, np.ndarray] | None:
    """The first step of :func:`exact_stop_scale` without sampling the whole exact-stop plan:
    each move's ratios (K, 3) in closed form on the joint polynomials ``poly`` of its moves
    (:mod:`fircnc.move_peaks`; those it does not hold for sampled on their own stretch) and the
    joints where each starts (K, n_joints, mm and rad). None where a move comes near a
    singularity: a bridged free axis is measured in sequence."""
    groups, long = near_groups(poly.near, plan, win.options.servo_rate)
    if long.any():
        return None
    ratio = polynomial_peaks(win.machine, poly, plan.pulse, plan.move_delays)
    start_joints = poly.start_joints.copy()
    for a, b in groups:  # in sequence, as the bridged free axis runs
        try:
            ratio[a:b], start_joints[a:b] = sequence_ratios(plan, a, b, win.machine, win.options.servo_rate,
                                                            win.cone, poly.start_joints[a])
        except UnreachableError:
            return None  # the whole plan's run names the line
    redo = np.where(~poly.holds & ~dilate(poly.near, 1))[0]
    if len(redo):
        try:
            ratio[redo], _ = sampled_rest_to_rest_ratios(plan, redo, win.machine, win.options.servo_rate, win.cone,
                                                         poly.start_joints[redo])
        except UnreachableError as exc:
            raise leaves_reach(exc, win.program, int(plan.lines[redo[exc.index]])) from None
    return ratio, start_joints


def exact_stop_scale(win: Window, scale: np.ndarray, start_joints: np.ndarray | None,
                     progress: Callable[[str, int, int], None] | None,
                     rest_moves: np.ndarray | None = None, resume: ExactStop | None = None,
                     max_duration: float = np.inf) -> ExactStop | None:
    """Feed scale per move (>= 1) at which each move, from rest to rest, meets the joint limits:
    Eqs. (14)-(15) iterated on the peaks of the exact-stop plan. The first step takes each
    move's peaks in closed form (:func:`_closed_form_exact_stop`), or samples the whole plan
    where a move comes near a singularity; later steps re-measure only the moves they changed
    (:func:`rest_to_rest_ratios`), then near a singularity the whole plan once more.
    Each move's scale is bracketed between the fastest known over its limits and the slowest
    known within them, so a step that overshot is bisected back.

    With ``resume`` (an earlier result: no first whole-plan measurement) the moves
    ``rest_moves`` (a mask: exact stops on both sides) take their own filters
    (:func:`own_filters`, chosen again on each measurement for ``SHAPE_STEPS`` steps), scaled
    in time with their pulse; one that becomes slower than in ``resume`` goes back to that.
    """
    program, machine, fir, free_move = win.program, win.machine, win.fir, win.free_move
    moves = program.move_count
    zero = np.zeros(moves - 1)
    redo, full = np.arange(moves), True
    feasible_at, over_at = np.full(moves, np.inf), np.zeros(moves)
    in_sequence = np.zeros(moves, dtype=bool)
    last_step, last_worst = np.ones(moves), np.zeros(moves)
    stalls = np.zeros(moves, dtype=int)
    plateau_scale, plateau_worst = scale.copy(), np.full(moves, np.inf)  # where each move's ratio last fell
    singular_since = False  # a stretch measured since the last whole-plan run came near a singularity
    own = np.zeros(moves, dtype=bool) if rest_moves is None else rest_moves & free_move
    if own.any() and resume is None:
        raise ValueError("own filters are chosen from an earlier result (resume)")
    if resume is not None:
        scale, full = resume.scale.copy(), False
        base_time = resume.move_time
        poly = resume.polynomials
    else:
        try:
            poly = joint_polynomials(machine, win.way[:-1], win.way[1:], win.cone, start_joints)
        except UnreachableError as exc:
            raise leaves_reach(exc, program, int(program.move_lines[exc.index])) from None
    # joint polynomials along the moves hold for the whole scaling (moves near a singularity are
    # measured with their group in sequence, see rest_to_rest_ratios)
    steady = poly
    for step in range(FEED_STEPS):
        if progress:
            progress("feed scaling", step + 1, FEED_STEPS)
        plan = win.make_plan(win.pulses(scale), zero, 0.0)
        if plan.duration > max_duration:
            return None  # slower than what it is meant to beat: not worth sampling
        win.guard(plan, scale)  # the moves measured alone or in sequence are samples of this plan too
        closed = _closed_form_exact_stop(win, plan, poly) if step == 0 and resume is None else None
        if step == 0 and resume is not None:
            ratio, move_start_joints = resume.ratio.copy(), resume.start_joints
        elif closed is not None:
            ratio, move_start_joints = closed
        elif full:
            ratio, move_start_joints = _whole_plan_ratios(win, plan, scale, start_joints)
            singular_since = False
        else:
            ratio, near_singular = _changed_move_ratios(win, plan, ratio, redo, move_start_joints, steady)
            singular_since |= near_singular
        # after the first steps, a move still over is slowed by at least 0.1 %: no long tail of tiny steps
        # moves once found over in sequence (the ticks fell differently on them) aim lower
        aim = np.where(in_sequence, SEQUENCE_AIM, EXACT_STOP_AIM)
        delays = plan.move_delays
        stretched = None if win.filter_share is None else ~np.isnan(win.filter_share[:, 0])
        alpha = np.where(free_move, rest_to_rest_step(ratio, plan.pulse, delays, aim, 1.001 if step >= 3 else 1.0,
                                                      time_scaled=stretched), 1.0)
        worst = ratio.max(axis=1)
        feasible = worst <= 1.0 - LIMIT_MARGIN
        # a move still over whose ratio has not fallen while its feed came down UNANSWERED times
        # (a bridged free axis that turns as it must at any feed) is not the feed's to repair:
        # sampling the plan at ever lower feeds only costs time (a random trunnion-bc-offset
        # window sampled 3.7 million ticks a step, 66 s, before its pole turns at rest planned it)
        fell = (worst <= (1.0 - PLATEAU_FALL) * plateau_worst) | feasible | (scale < plateau_scale)
        plateau_scale = np.where(fell, scale, plateau_scale)
        plateau_worst = np.where(fell, worst, plateau_worst)
        _refuse_crawl_or_unanswered(win, plan, scale, worst, feasible, plateau_scale, resume is None)
        # how each move still over its limits answered its last slow-down corrects its next step
        measured = np.zeros(moves, dtype=bool)
        measured[redo] = True
        answered = (measured | full) & (last_step > 1.0) & ~feasible
        alpha, stalled, exponent = _answered_steps(alpha, worst, aim, last_worst, last_step, answered,
                                                   step >= WEAK_FROM, free_move)
        # one near a singularity measured alone, over twice its limit, whose ratio twice answered its
        # slow-down weakly or not at all is measured in sequence from here on: alone, its stretch's
        # ends bridge the free axis as the plan does not (a random trunnion-ac program's move was
        # slowed 10^6 x for a jerk of its neighbour's bridge); one just over creeps to its limit
        if not full:
            stalls += answered & (stalled | (exponent < 0.5)) & (worst > STALLS_OVER)
            in_sequence |= (stalls >= STALLS_ALONE) & steady.near
        alpha = np.minimum(alpha, LARGEST_STEP)  # a model far off (a free axis bridged) never asks for hours
        last_worst = np.where(measured | full, worst, last_worst)
        # each move's scale is bracketed between the fastest known over its limits and the slowest
        # known within them; a step that overshot is bisected back up (log scale)
        if full:  # measured in sequence: that overrides a move measured alone, which is then
            # measured in sequence from here on (a free axis bridged across its ends, say)
            in_sequence |= ~feasible & np.isfinite(feasible_at)
        new, feasible_at, over_at = _bracketed_scale(scale, alpha, ratio, feasible, feasible_at, over_at, full,
                                                     step < BISECT_STEPS)
        new = np.where(free_move, new, scale)
        if own.any() and win.filter_share is not None:  # a move slower on its own filters goes back
            trial = win.pulses(new)
            give_up = own & (trial + win.total_delay(trial) > base_time * (1 + 1e-9))
            if give_up.any():
                share = win.filter_share.copy()
                share[give_up] = np.nan if resume.window.filter_share is None else resume.window.filter_share[give_up]
                win = replace(win, filter_share=share)
                new[give_up], ratio[give_up], own = resume.scale[give_up], resume.ratio[give_up], own & ~give_up
                scale = np.where(give_up, new, scale)  # as measured before: nothing to re-measure
        changed = np.abs(new - scale) > 1e-12 * scale
        reshape = own & (measured | full) if step < SHAPE_STEPS else np.zeros(moves, dtype=bool)
        if reshape.any():  # the rest-to-rest moves take their own filters, chosen on each measurement
            share = np.full((moves, fir.order), np.nan) if win.filter_share is None else win.filter_share.copy()
            now = plan.move_delays
            share[reshape], pulse_own = own_filters(win, ratio, plan.pulse, now, np.where(reshape)[0])
            settled = np.zeros(moves, dtype=bool)
            settled[reshape] = np.abs(pulse_own / plan.pulse[reshape] - 1.0) < 1e-3
            settled &= np.all(np.abs(share - (now / plan.pulse[:, None])) < 1e-3 * np.abs(share), axis=1)
            win = replace(win, filter_share=share)
            new[reshape] = pulse_own / win.base_pulse[reshape]
            changed = np.abs(new - scale) > 1e-12 * scale
            changed |= reshape & ~settled
            feasible_at[reshape], over_at[reshape] = np.inf, 0.0
        if not changed.any():
            if full or not singular_since:
                # stretches clear of singularities sample the plan's own ticks with the same
                # inverse kinematics as in sequence: only a bridged free axis can differ there
                break
            full = True  # converged move by move: measured once more in sequence before it counts
            continue
        last_step = np.where(changed & ~reshape, new / scale, 1.0)  # a new shape is not a slow-down
        scale = new
        redo = np.where(changed)[0]
        full = bool(in_sequence[redo].any())
    else:
        slowest = int(np.argmax(np.where(free_move, worst, -np.inf)))
        raise FircncError(f"feed scaling to the joint limits did not converge in {FEED_STEPS} steps (this move "
                          f"last at {worst[slowest]:.3g} of its limits; a larger --window may help)", program.source,
                          int(program.move_lines[slowest]))
    return ExactStop(scale, win, ratio, move_start_joints, poly)


def _whole_plan_ratios(win: Window, plan: Plan, scale: np.ndarray,
                       start_joints: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Each move's worst ratios (K, 3) on the whole exact-stop ``plan`` sampled in one run (a
    bridged free axis in sequence, as it will run) from the joints ``start_joints``, and the
    joints where each move starts (K, n_joints, mm and rad): later steps re-measure only the
    moves they change, from there."""
    traj = win.run(plan, scale, near=start_joints)
    first, stop = active_range(plan, traj.t)
    rate = win.options.servo_rate
    ratio = move_limit_ratios(worst_limit_ratios(win.machine, traj.joints, rate), first, stop, win.program.move_count)
    return ratio, traj.joints[np.minimum(np.searchsorted(traj.t, plan.start), len(traj.t) - 1)]


def _changed_move_ratios(win: Window, plan: Plan, ratio: np.ndarray, redo: np.ndarray,
                         move_start_joints: np.ndarray, steady: JointPolynomials) -> tuple[np.ndarray, bool]:
    """``ratio`` (K, 3) with the moves ``redo`` measured again on ``plan``
    (:func:`~fircnc.feed_scaling.rest_to_rest_ratios` on the joint polynomials ``steady``), and
    whether any of them came near a singularity; a move leaving the reach is a one-line error."""
    ratio = ratio.copy()
    try:
        ratio[redo], near_singular = rest_to_rest_ratios(plan, redo, win.machine, win.options.servo_rate,
                                                         win.cone, move_start_joints[redo], steady)
    except UnreachableError as exc:
        raise leaves_reach(exc, win.program, int(plan.lines[redo[exc.index]])) from None
    return ratio, near_singular


def _refuse_crawl_or_unanswered(win: Window, plan: Plan, scale: np.ndarray, worst: np.ndarray, feasible: np.ndarray,
                                plateau_scale: np.ndarray, first_scaling: bool) -> None:
    """Give up the feed scaling of ``plan`` (feed scales ``scale``, worst ratios ``worst`` (K)):
    :class:`~fircnc.window.FeedCrawl` where a move of ``win.crawl_moves`` is slowed over
    ``CRAWL_SCALE`` times in a plan over ``CRAWL_TICKS`` long (on the ``first_scaling`` only,
    not the own-filter one resumed from it); :class:`~fircnc.window.FeedUnanswered` in an
    impatient window where a move still over its limits (not ``feasible``) was slowed over
    ``UNANSWERED`` times since its ratio last fell (at ``plateau_scale``)."""
    program, free_move = win.program, win.free_move
    if win.crawl_moves is not None and first_scaling and win.ticks(plan) > CRAWL_TICKS:
        crawling = free_move & win.crawl_moves & (scale > CRAWL_SCALE)
        if crawling.any():
            slow = int(np.argmax(np.where(crawling, scale, 0.0)))
            raise FeedCrawl(f"the joint limits slow the move to {100 / scale[slow]:.2g} % of the programmed "
                            f"feed", program.source, int(plan.lines[slow]))
    hopeless = free_move & ~feasible & (scale > UNANSWERED * plateau_scale)
    if hopeless.any() and not win.patient:
        slow = int(np.argmax(np.where(hopeless, scale / plateau_scale, 0.0)))
        raise FeedUnanswered(
            f"the joint limits are not met by slowing the feed: the move's worst ratio stays "
            f"x{worst[slow]:.3g} at {100 / scale[slow]:.2g} % of the programmed feed (a singularity "
            f"or a move the machine cannot follow)", program.source, int(plan.lines[slow]))


def _answered_steps(alpha: np.ndarray, worst: np.ndarray, aim: np.ndarray, last_worst: np.ndarray,
                    last_step: np.ndarray, answered: np.ndarray, late: bool,
                    free_move: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The steps ``alpha`` (K) of the moves still over their limits after a slow-down by
    ``last_step`` (the mask ``answered``), corrected by how their worst ratio answered it
    (``last_worst`` -> ``worst``): one whose ratio did not fall (``stalled``: a bridged free
    axis that holds and ramps whatever the feed, say) takes twice that step (log scale), at most
    ``STALL_STEP``; where ``late``, one whose ratio falls less than its slow-down (the exponent
    e of the feed under 1/2) the step that exponent asks for, (r / aim)^(1/e), at most
    ``STALL_STEP`` (a move of a random mixed-bc program crept by 0.25 % a step and did not
    converge in 80). Returns the steps, the stalled mask and the exponents."""
    stalled = answered & (worst >= (1.0 - 1e-4) * last_worst)
    alpha = np.where(stalled & free_move, np.maximum(alpha, np.minimum(last_step**2, STALL_STEP)), alpha)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        exponent = np.log(last_worst / worst) / np.log(last_step)
        weak = answered & ~stalled & (exponent < 0.5) & late
        step_asked = np.exp(np.log(worst / aim) / np.maximum(exponent, 1e-3))
    alpha = np.where(weak & free_move, np.maximum(alpha, np.minimum(step_asked, STALL_STEP)), alpha)
    return alpha, stalled, exponent


def _bracketed_scale(scale: np.ndarray, alpha: np.ndarray, ratio: np.ndarray, feasible: np.ndarray,
                     feasible_at: np.ndarray, over_at: np.ndarray, whole_plan: bool,
                     may_speed_up: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The next feed scale of each move (K) from its step ``alpha`` at ``scale``, bracketed
    between the fastest scale known over its limits (``over_at``) and the slowest known within
    them (``feasible_at``), and both brackets updated with this measurement (its worst ratios
    ``ratio`` (K, 3), ``feasible`` or not; ``whole_plan``: measured in sequence, which overrides
    a feasible scale found measured alone). A feasible move within ``CLOSE_ENOUGH`` of its
    limits is done; a wide bracket is bisected (log scale) while ``may_speed_up``; afterwards
    steps only slow down, as the plain Eqs. (14)-(15) iteration, which always ends."""
    if whole_plan:
        feasible_at = np.where(feasible, feasible_at, np.inf)
    feasible_at = np.where(feasible, np.minimum(feasible_at, scale), feasible_at)
    close = feasible & (ratio.max(axis=1) >= CLOSE_ENOUGH)
    over_at = np.where(feasible & ~close, over_at, np.maximum(over_at, scale))
    bracketed = np.isfinite(feasible_at) & (over_at > 0) & (over_at < feasible_at)
    wide = bracketed & (feasible_at > BRACKET_WIDTH * over_at)
    new = scale * alpha
    new = np.where(~feasible & np.isfinite(feasible_at), np.minimum(new, feasible_at), new)
    if may_speed_up:
        new = np.where(wide, np.sqrt(feasible_at * over_at), np.where(bracketed, feasible_at, new))
    else:
        new = scale * alpha
    return new, feasible_at, over_at


def with_own_filters(base: ExactStop, moves: np.ndarray, start_joints: np.ndarray | None,
                     progress: Callable[[str, int, int], None] | None, max_duration: float = np.inf) -> ExactStop:
    """``base`` with the moves of the mask ``moves`` (exact stops on both sides) on their own
    filters where that measures faster from rest to rest than ``base`` has them; the others kept.
    The scaling gives up (``base`` returned) where a step's plan lasts over ``max_duration`` s."""
    own = exact_stop_scale(base.window, base.scale, start_joints, progress, moves, resume=base,
                           max_duration=max_duration)
    if own is None or own.window.filter_share is None:  # given up, or none took own filters
        return base
    slower = moves & (own.move_time >= base.move_time)
    if not slower.any():
        return own
    share = own.window.filter_share.copy()
    share[slower] = np.nan if base.window.filter_share is None else base.window.filter_share[slower]
    return ExactStop(np.where(slower, base.scale, own.scale), replace(own.window, filter_share=share),
                     np.where(slower[:, None], base.ratio, own.ratio), base.start_joints, base.polynomials)
