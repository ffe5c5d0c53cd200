"""Local repair rules of a measured window: which corners blend less and which moves slow down.

Given the servo samples of a planned window, each with its worst joint limit ratios and its
errors against the tolerances, and the moves [first, stop) active at it, these rules say per
pass by what factor each corner's overlap shrinks and which samples take a feed cut instead:
tolerance (:func:`tolerance_shrink`) and limits (:func:`limit_shrink`), the cheaper repair of
each. Units: mm, s, rad. No I/O.
"""

from __future__ import annotations

import numpy as np

from fircnc.feed_scaling import LIMIT_MARGIN, move_limit_ratios
from fircnc.machine import Machine
from fircnc.rows import max_rows

LIMIT_SHRINK = 0.7  # overlap factor per pass at a corner well over a joint limit
SHARP_SHARE = 0.5  # a sample out of tolerance shrinks the corners near it turning this share of the sharpest
STOPPED_SHARE = 0.1  # a corner blended over less than this share of its filter delay counts as stopped
CURVE_TURN = 0.25  # rad: a sample out of tolerance whose corners all turn at most this lies on a curve
TOLERANCE_SHRINK = 0.98  # a sample r times over its tolerance: its corners or moves by this / r^(1/2)


def ranges_to_pairs(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flatten index ranges [lo, hi) per sample into (sample, index) pairs and group starts."""
    counts = hi - lo
    sample = np.repeat(np.arange(len(lo)), counts)
    index = np.repeat(lo, counts) + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return sample, index, np.cumsum(counts) - counts


def near_corners(first: np.ndarray, stop: np.ndarray, moves: int) -> tuple[np.ndarray, np.ndarray]:
    """Corners [lo, hi) that may shape a sample: between the moves [first - 1, stop)."""
    lo = np.clip(first - 1, 0, max(moves - 2, 0))
    hi = np.clip(stop, lo, max(moves - 1, 0))
    return lo, hi


STIFF_FROM = 2.0  # a shorter blend that took the limit ratios near it from at most this
STIFF_RISE = 1.1  # up by over this factor marks a stiff corner (see limit_shrink)
JOINT_SMOOTH_TURN = np.radians(30.0)  # a corner whose joint motion turns less goes on through it


def joint_smooth_corners(start_joints: np.ndarray, machine: Machine) -> np.ndarray:
    """(K-1) mask of the corners where the joint motion goes on smoothly: the chords of the joints
    (from the joints ``start_joints`` (K, n; mm, rad) where each move starts, each joint in units
    of its velocity limit) turn by less than :data:`JOINT_SMOOTH_TURN` there (the chords of a
    rotary sweep, a smooth curve). The last corner, whose second chord is not known, is not."""
    chords = np.diff(start_joints, axis=0) / machine.limit_table()[:, 0]
    smooth = np.zeros(max(len(start_joints) - 1, 0), dtype=bool)
    if len(chords) >= 2:
        a, b = chords[:-1], chords[1:]
        length = np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
        smooth[:len(a)] = (length > 0) & ((a * b).sum(axis=1) > np.cos(JOINT_SMOOTH_TURN) * length)
    return smooth


def near_worst(ratios: np.ndarray, first: np.ndarray, stop: np.ndarray, moves: int) -> np.ndarray:
    """(K-1) worst joint limit ratio of the samples each corner may shape (:func:`near_corners`)."""
    worst = np.zeros(max(moves - 1, 0))
    lo, hi = near_corners(first, stop, moves)
    sample, corner, _ = ranges_to_pairs(lo, hi)
    np.maximum.at(worst, corner, max_rows(ratios)[sample])
    return worst


def limit_shrink(ratios: np.ndarray, first: np.ndarray, stop: np.ndarray, pulse: np.ndarray,
                  overlap: np.ndarray, shrink: np.ndarray, order: np.ndarray,
                  stiff: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Overlap factor (<= 1) for the corners near a sample over a joint limit, and the mask of
    over-limit samples that need a lower feed instead.

    Each over-limit sample (worst ratio r) is repaired the cheaper way: a feed cut by r^(1/e)
    costs about r^(1/e) - 1 times the pulses ``pulse`` (s) of the moves under way, e the lowest
    exponent ``order`` (K) observed on them (1 at first: acceleration and jerk of blended moves
    follow the feed linearly, Eq. 15; lower where the feed hardly helps); shorter overlaps cost at most
    the overlaps ``overlap`` (s) of the corners near it. On a smooth curve of short moves, where
    the pulse train itself is too fast, the feed cut is cheap and the blends would not help; at
    a sharp corner between long moves, the shorter blend is. A committed move (``pulse`` inf)
    cannot be slowed: a sample it shapes takes the shorter blends. A sample with no free corner
    near, or with its corners already close to an exact stop (``shrink`` < 0.05), takes the feed cut.
    A corner in the mask ``stiff`` (K-1), where a shorter blend made the joint limits worse and
    the joints go on smoothly through it (the chords of a rotary sweep: stopping the joints there
    raises the jerk of the moves beside), is never shortened for a limit: a sample with only
    stiff corners near takes the feed cut.
    """
    moves = len(pulse)
    worst = max_rows(ratios)
    over = worst > 1.0 - LIMIT_MARGIN
    lo, hi = near_corners(first, stop, moves)
    factor = np.ones(max(moves - 1, 0))
    stuck = over & (hi <= lo)
    near = np.where(over & (hi > lo))[0]
    if len(near):
        sample, corner, group = ranges_to_pairs(lo[near], hi[near])
        pliant = np.ones(len(corner), dtype=bool) if stiff is None else ~stiff[corner]
        blend_cost = np.add.reduceat(np.where(pliant, overlap[corner], 0.0), group)
        closed = (np.maximum.reduceat(np.where(pliant, shrink[corner], 0.0), group) < 0.05) \
            & np.logical_or.reduceat(pliant, group)
        all_stiff = ~np.logical_or.reduceat(pliant, group)
        begin, last = moves_under_way(first[near], stop[near], moves)
        exponent = np.minimum.reduceat(np.append(order, np.inf), np.column_stack([begin, last]).ravel())[::2]
        free_pulses, committed = pulse_sums(pulse, begin, last)
        feed_cost = np.where(committed > 0, np.inf, (worst[near] ** (1.0 / exponent) - 1.0) * free_pulses)
        by_feed = closed | all_stiff | (feed_cost <= blend_cost)
        stuck[near] = by_feed
        shrink_corner = ~by_feed[sample] & pliant
        np.minimum.at(factor, corner[shrink_corner], LIMIT_SHRINK)
        # corners nearly stopped already stop fully (their last few % of overlap may be what
        # the feed does not answer: a window seam's committed tail)
        np.minimum.at(factor, corner[closed[sample] & pliant], 0.0)
    return factor, stuck


def moves_under_way(first: np.ndarray, stop: np.ndarray, moves: int) -> tuple[np.ndarray, np.ndarray]:
    """Moves [begin, last) under way at samples whose active range is [first, stop); a sample
    with none under way counts for the next move."""
    return first.clip(max=moves), np.maximum(stop, first + 1).clip(max=moves)


def pulse_sums(pulse: np.ndarray, begin: np.ndarray, last: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum (s) of the pulses ``pulse`` (K, s; inf for a committed move, which cannot be slowed)
    of the free moves among [begin, last) per sample (what slowing them all by a factor 1 + x
    costs, times x), and how many committed moves are among them."""
    committed = ~np.isfinite(pulse)
    starts = np.concatenate([[0.0], np.cumsum(np.where(committed, 0.0, pulse))])
    held = np.concatenate([[0], np.cumsum(committed)])
    return starts[last] - starts[begin], held[last] - held[begin]


def corner_turns(tip: np.ndarray) -> np.ndarray:
    """(K-1) angle (rad) by which the tool tip's direction turns at each corner of the
    waypoints ``tip`` (W, 3, mm); pi next to a move that does not move the tip."""
    d = np.diff(tip, axis=0)
    length = np.linalg.norm(d, axis=1)
    cos = np.einsum("ki,ki->k", d[:-1], d[1:]) / np.maximum(length[:-1] * length[1:], 1e-300)
    return np.where((length[:-1] > 1e-12) & (length[1:] > 1e-12), np.arccos(np.clip(cos, -1.0, 1.0)), np.pi)


def tolerance_shrink(tip_err: np.ndarray, axis_err: np.ndarray, first: np.ndarray, stop: np.ndarray,
                      corner_pos: np.ndarray, corner_ori: np.ndarray, moves: int,
                      path_pos: np.ndarray, path_ori: np.ndarray, pulse: np.ndarray, overlap: np.ndarray,
                      corner_turn: np.ndarray, overlap_share: np.ndarray, sharpest_only: bool = False,
                      feed_allowed: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """Factor (<= 1) for the overlap of every corner blended at a sample out of tolerance, the
    feed step (>= 1, K) of the moves repaired by a lower feed instead, and the worst error over
    its tolerance (> 1: out of tolerance).

    A sample may belong to the corners between the moves ``[first - 1, stop)``; its tolerance
    is the tightest of theirs. A sample on a single move has nothing to blend. Where every
    corner near a sample is an exact stop (tolerance 0 in ``corner_pos`` / ``corner_ori``), the
    tolerances of the path there hold instead, ``path_pos`` mm / ``path_ori`` rad (K-1, those
    the program or command line sets at each corner: G61 stops at a corner, it does not tighten
    the path; a bridged free axis near a singularity tilts the tool axis by up to the cone).
    ``corner_turn`` (K-1, rad) is how far the tool tip's direction turns at each corner; with
    ``sharpest_only``, a sample out of the position tolerance shrinks only the corners near it that turn at least
    ``SHARP_SHARE`` of the sharpest one there: on a curve of short moves dozens of nearly
    straight corners are under way with the one that pulls the path off, and shrinking their
    full overlaps costs time without moving the path.

    Each sample out of tolerance (error r times its tolerance) is repaired the cheaper way, as
    over a limit (:func:`limit_shrink`): shorter overlaps cost the time they take off the
    overlaps ``overlap`` (s) of the corners that shrink; a lower feed costs about r^(1/2) - 1
    times the pulses ``pulse`` (s; inf: committed) of the moves under way. On a smooth curve of
    short moves (no corner near the sample turning over ``CURVE_TURN``, most overlapping by the
    whole filter delay: ``overlap_share``, K-1, is each corner's overlap over the delay that
    bounds it, see :meth:`fircnc.window.Window.make_plan`; a corner under ``STOPPED_SHARE`` of it counts as
    stopped, turning nothing) the filters act as a moving average, whose pull-in follows the
    feed squared (0.5 curvature F^2 (T1^2 + T2^2) / 12, see the method notes): there the feed
    is cheap, while shortening dozens of full overlaps turns the pulse train into stops (a
    0.1 mm spiral at 0.01 mm planned 12x slower than at 0.05 mm). At a sharp corner between
    long moves the shorter blend is cheap. Not ``feed_allowed``: the corners shrink.
    """
    factor, feed_step = np.ones(max(moves - 1, 0)), np.ones(moves)
    if moves < 2:
        return factor, feed_step, 0.0
    c_lo, c_hi = near_corners(first, stop, moves)
    blended = c_hi > c_lo
    c_lo, c_hi = c_lo[blended], c_hi[blended]
    if len(c_lo) == 0:
        return factor, feed_step, 0.0
    sample, corner, group = ranges_to_pairs(c_lo, c_hi)
    # an exact-stop corner (tolerance 0) bounds nothing: the path passes through it
    tp = np.minimum.reduceat(np.where(corner_pos[corner] > 0, corner_pos[corner], np.inf), group)
    to = np.minimum.reduceat(np.where(corner_ori[corner] > 0, corner_ori[corner], np.inf), group)
    tp = np.where(np.isfinite(tp), tp, np.maximum(np.minimum.reduceat(path_pos[corner], group), 1e-6))
    to = np.where(np.isfinite(to), to, np.maximum(np.minimum.reduceat(path_ori[corner], group), 1e-6))
    tip_over, axis_over = tip_err[blended] / tp, axis_err[blended] / to
    over = np.maximum(tip_over, axis_over)
    worst = over[sample]
    # a corner stopped or nearly (under a tenth of its delay left) no longer pulls the path off
    # much: the path runs (nearly) through it (arcs-pocket at 0.01 mm shrank a 90 deg corner
    # for 25 passes, 1 ms a pass at the end, while the arc's chords beside it, gentler, held
    # the error at 21x and then 1.2x)
    turn = np.where(overlap_share[corner] > STOPPED_SHARE, corner_turn[corner], 0.0)
    sharpest = np.maximum.reduceat(turn, group)
    if sharpest_only:
        minor = (tip_over >= axis_over)[sample] & (turn < SHARP_SHARE * sharpest[sample])
        worst = np.where(minor, 1.0, worst)
    out = worst > 1.0  # (unbuffered minimum.at is slow: only the pairs that shrink)
    if not out.any():
        return factor, feed_step, float(over.max())
    corner_factor = TOLERANCE_SHRINK / np.sqrt(np.maximum(worst, 1.0))
    blend_cost = np.add.reduceat(np.where(out, overlap[corner] * (1.0 - corner_factor), 0.0), group)
    # a sharp corner near the sample is what pulls the path off; where all turn gently, the
    # curve they make, whose pull-in the feed answers where most of those corners overlap by the
    # whole filter delay (a corner timed shorter is timed again longer at a lower feed, to the
    # same error: a 0.2 mm chord arc at 0.002 mm took 60 passes of feed cuts that changed nothing)
    full = overlap_share[corner] >= 1.0 - 1e-9
    mostly_full = 2 * np.add.reduceat(full.astype(int), group) >= c_hi - c_lo
    on_curve = (over > 1.0) & (sharpest <= CURVE_TURN) & mostly_full & feed_allowed
    begin, last = moves_under_way(first[blended], stop[blended], moves)
    step = np.sqrt(over) / TOLERANCE_SHRINK
    # (committed moves under way cannot be slowed: the free ones are, where there are any; so
    # a new window's first moves are slowed, not its seam's corners stopped, where the last
    # window slowed its own for the curve)
    free_pulses, committed = pulse_sums(pulse, begin, last)
    by_feed = on_curve & (committed < last - begin) & ((step - 1.0) * free_pulses < blend_cost)
    if by_feed.any():  # each move under way at such a sample takes the largest step of those samples
        feed_step = np.maximum(move_limit_ratios(np.where(by_feed, step, 1.0)[:, None, None], first[blended],
                                                 stop[blended], moves)[:, 0], 1.0)
        # a corner between two moves slowed for the curve is repaired by that alone: both at once
        # overshot (swarf-ruled at 0.002 mm: 5.2x over, then 0.78x, slower than corner mode by 23 %)
        slowed = (feed_step > 1.0) & np.isfinite(pulse)  # a committed move is not slowed
        out &= ~by_feed[sample] & ~(slowed[corner] & slowed[corner + 1])
    np.minimum.at(factor, corner[out], corner_factor[out])
    return factor, feed_step, float(over.max())
