"""Feed scaling of moves between exact stops to the joint limits, Eqs. (14)-(15).

Each move of an exact-stop plan (no overlaps) is measured alone, at rest on both sides: its
worst joint velocity, acceleration and jerk ratios, in closed form where its joint polynomial
holds (:mod:`fircnc.move_peaks`), else sampled at the servo rate (in sequence with its group
near a singularity, whose bridged free axis depends on the motion on both sides); then the
feed is scaled by the ratios (Eqs. 14-15) or by the model of a box chain
(:func:`rest_to_rest_step`). Units: mm, s, rad. No I/O.
"""

from __future__ import annotations

import numpy as np

from fircnc.kinematics import UnreachableError, bridge_reach, inverse_kinematics, rotary_solutions
from fircnc.machine import Machine
from fircnc.measure import joint_derivatives, worst_limit_ratios
from fircnc.move_peaks import JointPolynomials, joint_polynomials, polynomial_peaks
from fircnc.rows import any_rows, by_chunks, max_last, true_runs, unit_rows
from fircnc.trajectory import Plan, active_range, dilate, evaluate

LIMIT_MARGIN = 1e-6  # planned ratios stay below 1 - margin


def move_limit_ratios(ratios: np.ndarray, first: np.ndarray, stop: np.ndarray, moves: int) -> np.ndarray:
    """(K, 3): worst velocity, acceleration and jerk ratio of any joint while each move is under way,
    from the ratios (N, 3, n_joints) of each sample, or their worst over the joints (N, 3).

    A sample with no move under way counts for the next one. ``first`` and ``stop`` are
    non-decreasing over the samples, so the samples where move k is under way are one run
    [a_k, b_k). The samples are cut at every run's ends into pieces, each piece's maximum taken
    in one pass (``reduceat``), and each run's maximum over its pieces on a sparse table of
    maxima over 2^j pieces: exact maxima, with no temporaries the size of the samples."""
    stop = np.maximum(stop, first + 1).clip(max=moves)
    if len(stop) > 1 and ((np.diff(first) < 0).any() or (np.diff(stop) < 0).any()):
        raise ValueError("the moves under way must not go back over the samples (see active_range)")
    k = np.arange(moves)
    a = np.searchsorted(stop, k, side="right")  # the first sample with move k (or a later one) under way
    b = np.searchsorted(first, k, side="right")  # the first sample with move k complete
    length = np.maximum(b - a, 0)
    out = np.zeros((moves, 3))
    if not length.any():
        return out
    cuts = np.unique(np.concatenate([a, b]))
    cuts = cuts[cuts < len(ratios)]
    worst = ratios if ratios.ndim == 2 else by_chunks(max_last, ratios)
    worst = np.maximum.reduceat(worst, cuts, axis=0)  # piece i: samples [cuts[i], cuts[i + 1])
    a, b = np.searchsorted(cuts, a), np.searchsorted(cuts, b)  # runs of pieces [a, b)
    length = np.maximum(b - a, 0)
    level = np.frexp(np.maximum(length, 1))[1] - 1  # floor(log2(length)), exact on integers
    table = worst  # table[i]: the maximum over pieces [i, i + 2^j)
    for j in range(int(level.max()) + 1):
        span = 1 << j
        rows = np.where((level == j) & (length > 0))[0]
        out[rows] = np.maximum(table[a[rows]], table[b[rows] - span])
        if j < level.max():
            table = np.maximum(table[:-span], table[span:])
    return out


REST_TICKS = 3  # samples at rest before and after a move measured alone


def rest_to_rest_ratios(plan: Plan, moves: np.ndarray, machine: Machine, rate: float, cone: float,
                        start_joints: np.ndarray, polynomials: JointPolynomials | None = None) -> tuple[np.ndarray, bool]:
    """(len(moves), 3): worst joint velocity, acceleration and jerk ratio of each listed move of
    an exact-stop plan (no overlaps), and whether any came near a singularity.

    Moves take their peaks in closed form (:mod:`fircnc.move_peaks`, on ``polynomials`` of all
    the plan's moves where given) where that holds, others are sampled alone
    (:func:`sampled_rest_to_rest_ratios`); with ``polynomials``, the moves near a singularity are
    sampled with their group in sequence (:func:`near_groups`). ``start_joints`` (len(moves), n_joints): the joints
    where each move starts (mm, rad). Raises :class:`UnreachableError` whose ``index`` is the
    place in ``moves`` of the move that fails.
    """
    moves = np.asarray(moves, dtype=int)
    ratio = np.zeros((len(moves), 3))
    sampled = np.ones(len(moves), dtype=bool)
    closed = np.ones(len(moves), dtype=bool)
    if polynomials is not None and polynomials.near.any():
        # moves near a singularity: their whole group, in sequence, from the joints where it starts
        groups, long = near_groups(polynomials.near, plan, rate)
        closed &= ~long[moves]
        for a, b in groups:
            listed = (moves >= a) & (moves < b)
            if listed.any():
                try:
                    group, _ = sequence_ratios(plan, a, b, machine, rate, cone, polynomials.start_joints[a])
                except UnreachableError as exc:
                    raise UnreachableError(str(exc), int(np.argmax(listed))) from None
                ratio[listed] = group[moves[listed] - a]
                sampled[listed] = closed[listed] = False
    if closed.any():
        listed = moves[closed]
        if polynomials is None:
            try:
                poly = joint_polynomials(machine, plan.waypoints[listed], plan.waypoints[listed + 1], cone,
                                         start_joints[int(np.argmax(closed))])
            except UnreachableError as exc:
                raise UnreachableError(str(exc), int(np.where(closed)[0][exc.index])) from None
        else:
            poly = polynomials.take(listed)
        ratio[closed] = polynomial_peaks(machine, poly, plan.pulse[listed], plan.move_delays[listed])
        sampled[closed] = ~poly.holds
    if not sampled.any():
        return ratio, False
    try:
        ratio[sampled], near = sampled_rest_to_rest_ratios(plan, moves[sampled], machine, rate, cone,
                                                           start_joints[sampled])
    except UnreachableError as exc:
        raise UnreachableError(str(exc), int(np.where(sampled)[0][exc.index])) from None
    return ratio, near


GROUP_SAMPLES = 20000  # the most servo ticks measured together in sequence near a singularity


def near_groups(near: np.ndarray, plan: Plan, rate: float) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Moves [a, b) of an exact-stop ``plan`` measured together in sequence: each run of moves
    that come near a singularity (mask ``near``), with one move more on each side (the bridged
    free axis of a run depends on the motion on both sides of it, which starts and ends at rest
    there), for runs of at most :data:`GROUP_SAMPLES` ticks at ``rate`` Hz; and the mask of the
    near moves in longer runs, which are measured one by one and then in the whole plan (a long
    run re-sampled at every step of the feed scaling would cost more than that)."""
    groups, long = [], np.zeros(len(near), dtype=bool)
    for a, b in true_runs(dilate(near, 1)):
        if (plan.end[b - 1] - plan.start[a]) * rate <= GROUP_SAMPLES:
            groups.append((a, b))
        else:
            long[a:b] = near[a:b]
    return groups, long


def sequence_ratios(plan: Plan, first_move: int, stop_move: int, machine: Machine, rate: float, cone: float,
                    start_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(stop_move - first_move, 3) worst joint ratios of the moves [first_move, stop_move) of an
    exact-stop plan sampled in sequence on its ticks, from a few ticks before the first starts
    (at rest, at the joints ``start_joints``, mm and rad) to a few after the last ends, and the
    joints where each starts. Raises :class:`UnreachableError` whose ``index`` is the sample."""
    lo = int(np.ceil(plan.start[first_move] * rate - 1e-9)) - REST_TICKS
    hi = int(np.floor(plan.end[stop_move - 1] * rate + 1e-9)) + REST_TICKS
    t = np.arange(lo, hi + 1) / rate
    tip, axis = _at_rest_beside(plan, t, np.full(len(t), first_move), np.full(len(t), stop_move))
    joints = inverse_kinematics(machine, tip, axis, start=start_joints, singular_cone=cone)
    first, stop = active_range(plan, t)
    ratios = worst_limit_ratios(machine, joints, rate)
    inside = (first >= first_move) & (np.maximum(stop, first + 1) <= stop_move)
    ratio = move_limit_ratios(ratios[inside], first[inside], stop[inside], len(plan.pulse))[first_move:stop_move]
    at_start = joints[np.minimum(np.searchsorted(t, plan.start[first_move:stop_move] - 1e-12), len(t) - 1)]
    return ratio, at_start


def _at_rest_beside(plan: Plan, t: np.ndarray, first_move: np.ndarray, stop_move: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Tool tips (N, 3, mm) and unit axes of an exact-stop ``plan`` at times ``t`` (s) where each
    sample measures the moves [first_move, stop_move) (N each) at rest on both sides: before the
    first starts it holds its start point, after the last ends its end point, where the plan
    runs the move before to its end and starts the next (the jerk of a violent 0.01 mm move's
    last ticks was counted for the 37 mm move measured after it, slowed with it 512x)."""
    pq = evaluate(plan, t)
    before, after = t < plan.start[first_move], t >= plan.end[stop_move - 1]
    pq[before] = plan.waypoints[first_move[before]]
    pq[after] = plan.waypoints[stop_move[after]]
    return pq[:, :3], unit_rows(pq[:, 3:] - pq[:, :3])


def sampled_rest_to_rest_ratios(plan: Plan, moves: np.ndarray, machine: Machine, rate: float, cone: float,
                                start_joints: np.ndarray) -> tuple[np.ndarray, bool]:
    """(len(moves), 3): worst joint velocity, acceleration and jerk ratio of each listed move of
    an exact-stop plan (no overlaps), each sampled on its own stretch of the plan's servo ticks
    (from a few ticks before it starts until a few after it ends, at rest on both sides).

    The stretches are solved in one inverse-kinematics call where no sample is near a
    singularity (the motion is continuous within each; between them the solution continues
    on the nearest branch and turn), else one by one from the joints ``start_joints[k]``
    (mm, rad) where the move starts; differences never span two stretches. Raises
    :class:`UnreachableError` whose ``index`` is the place in ``moves`` of the move that fails.
    Also returns whether any stretch came near a singularity.
    """
    moves = np.asarray(moves, dtype=int)
    first = np.ceil(plan.start[moves] * rate - 1e-9).astype(int) - REST_TICKS
    last = np.floor(plan.end[moves] * rate + 1e-9).astype(int) + REST_TICKS
    counts = last - first + 1
    segment = np.repeat(np.arange(len(moves)), counts)
    begins = np.cumsum(counts) - counts
    t = (np.repeat(first, counts) + np.arange(counts.sum()) - np.repeat(begins, counts)) / rate
    tip, axis = _at_rest_beside(plan, t, moves[segment], moves[segment] + 1)
    _, free, _ = rotary_solutions(machine, axis, bridge_reach(cone))
    singular = np.zeros(len(moves), dtype=bool)
    np.logical_or.at(singular, segment, any_rows(free))
    joints = np.empty((len(t), len(machine.joints)))
    def solve(rows: np.ndarray, start: np.ndarray) -> None:
        try:
            joints[rows] = inverse_kinematics(machine, tip[rows], axis[rows], start=start, singular_cone=cone)
        except UnreachableError as exc:  # named by the move (its place in ``moves``), not the sample
            raise UnreachableError(str(exc), int(segment[rows[exc.index]])) from None

    plain = np.where(~singular[segment])[0]
    if len(plain):
        solve(plain, start_joints[int(np.argmax(~singular))])
    for k in np.where(singular)[0]:
        solve(np.arange(begins[k], begins[k] + counts[k]), start_joints[k])
    # a difference counts for the move if the sample it is assigned to (as in
    # limit_ratio_series) is one where the move is under way (as in move_limit_ratios)
    under_way = (t >= plan.start[moves][segment] - 1e-12) & (t < plan.end[moves][segment])
    limits = machine.limit_table()
    out = np.zeros((len(moves), 3))
    for order, deriv in enumerate(joint_derivatives(joints, rate)):
        span, middle = order + 1, (order + 2) // 2  # a difference spans span + 1 samples
        counts = (segment[:-span] == segment[span:]) & under_way[middle:middle + len(deriv)]
        worst = np.where(counts, max_last(np.abs(deriv) / limits[:, order]), 0.0)
        np.maximum.at(out[:, order], segment[:-span], worst)
    return out, bool(singular.any())


TIME_SCALING_ORDER = np.array([1.0, 2.0, 3.0])


def feed_scale_step(ratio: np.ndarray, order: np.ndarray, target: float = 1.0, min_step: float = 1.0) -> np.ndarray:
    """alpha per move from its worst ratios (K, 3), Eqs. (14)-(15).

    A ratio r of a quantity that grows as feed^e needs the feed divided by r^(1/e): Eq. (14)
    takes e = 1, 2, 3 for velocity, acceleration and jerk (pure time scaling), Eq. (15) e = 1
    for the ramps, where fixed filter delays make acceleration and jerk linear in the feed.
    ``order`` (K, 3) holds the exponent observed on each move (between 1 and 3); ``target``
    is the ratio aimed at; a move over it is slowed by at least the factor ``min_step``.
    """
    goal = target * (1.0 - 2 * LIMIT_MARGIN)
    over = ratio > target * (1.0 - LIMIT_MARGIN)
    alpha = np.where(over, np.maximum((np.maximum(ratio, goal) / goal) ** (1.0 / order), min_step), 1.0)
    return alpha.max(axis=1)


def box_products(pulse: np.ndarray, delays: np.ndarray) -> np.ndarray:
    """(K, 3) products P_1, P_2, P_3 of the largest 1, 2, 3 widths (s, s^2, s^3) of each move's
    box chain {Tv, T1, ..., Tn}: pulses ``pulse`` (K) and filters ``delays`` (K, n) s. The
    velocity, acceleration and jerk peaks of a straight move of length L are L / P_q."""
    widths = -np.sort(-np.column_stack([pulse, delays]), axis=1)
    products = np.cumprod(widths, axis=1)
    return products[:, :3] if products.shape[1] >= 3 else np.pad(products, ((0, 0), (0, 3 - products.shape[1])), mode="edge")


def rest_to_rest_step(ratio: np.ndarray, pulse: np.ndarray, delays: tuple[float, ...] | np.ndarray,
                      aim: float | np.ndarray = 1.0, min_step: float = 1.0,
                      time_scaled: np.ndarray | None = None) -> np.ndarray:
    """alpha per move (K) over a limit that brings its rest-to-rest ratios (K, 3) to ``aim``, Eqs. (14)-(15).

    A move's velocity pulse of ``pulse`` s (K) through the FIR chain is a chain of box filters
    of widths {Tv, T1, ..., Tn}: on a straight joint motion its velocity, acceleration and jerk
    peaks are L / w1, L / (w1 w2) and L / (w1 w2 w3) for the widths sorted w1 >= w2 >= w3. So
    a ratio r at Tv becomes r P(Tv) / P(alpha Tv) at the feed / alpha, P the product of the
    largest 1, 2 or 3 widths: exponent 1 for long moves (Eq. 15), 0 while the pulse is shorter
    than the filters (a short move's peaks do not follow its feed until Tv reaches them). The
    smallest alpha whose predicted ratios all meet the target is found by bisection (log scale);
    curved joint motion answers a little differently, which the measured iteration corrects.
    ``delays`` (s) are the chain's (n,) or each move's (K, n); the filters of the moves in
    ``time_scaled`` (K) stretch with their pulse (exponents 1, 2, 3: Eq. 14).
    """
    goal = np.reshape(aim * (1.0 - 2 * LIMIT_MARGIN), (-1, 1))
    over = (ratio > 1.0 - LIMIT_MARGIN).any(axis=1)
    filters = np.broadcast_to(np.asarray(delays, dtype=float), (len(pulse), np.shape(delays)[-1]))
    stretch = np.zeros(len(pulse), dtype=bool) if time_scaled is None else time_scaled

    def peaks_product(tv: np.ndarray) -> np.ndarray:
        return box_products(tv, np.where(stretch[:, None], filters * (tv / pulse)[:, None], filters))

    base = peaks_product(pulse)
    lo, hi = np.zeros(len(pulse)), np.full(len(pulse), np.log(1e6))
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        predicted = ratio * base / peaks_product(pulse * np.exp(mid))
        meets = (predicted <= goal).all(axis=1)
        lo, hi = np.where(meets, lo, mid), np.where(meets, mid, hi)
    return np.where(over, np.maximum(np.exp(hi), min_step), 1.0)


def observed_order(ratio_before: np.ndarray, ratio_after: np.ndarray, alpha: np.ndarray,
                   lowest: float = 1.0, fallback: np.ndarray = TIME_SCALING_ORDER) -> np.ndarray:
    """How fast each ratio fell with the feed, log(r0 / r1) / log(alpha), clipped to [lowest, 3]."""
    with np.errstate(divide="ignore", invalid="ignore"):
        order = np.log(ratio_before / ratio_after) / np.log(alpha)[:, None]
    valid = np.isfinite(order) & (alpha[:, None] > 1.0 + 1e-6) & (ratio_before > 1e-9) & (ratio_after > 1e-9)
    return np.where(valid, np.clip(order, lowest, 3.0), fallback)
