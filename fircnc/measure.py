"""Measurements on a sampled trajectory: joint derivatives, limit ratios, path and axis errors.

Joint velocity, acceleration and jerk are backward finite differences at the servo period
(what a drive sees and what users compute from a log). Path errors are distances of each
sample to the programmed polyline. Units: mm, rad, s. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fircnc.rows import by_chunks, cross_rows, max_last, row_dot, row_norm, unit_rows
from fircnc.machine import Machine


def joint_derivatives(joints: np.ndarray, rate: float) -> list[np.ndarray]:
    """[velocity (N-1), acceleration (N-2), jerk (N-3)] by finite differences, per joint."""
    out = []
    d = joints
    for order in (1, 2, 3):
        d = np.diff(d, axis=0)
        out.append(d * rate**order)
    return out


def limit_ratio_series(machine: Machine, joints: np.ndarray, rate: float) -> np.ndarray:
    """(N, 3, n_joints): |v|/V, |a|/A, |j|/J at each sample (0 where undefined).

    A difference is assigned to the middle of the samples it spans (rounded up), so a
    violation is attributed to the time where it happens.
    """
    limits = machine.limit_table()
    return by_chunks(lambda rows: _limit_ratios(limits, rows, rate), joints, margin=3)


def worst_limit_ratios(machine: Machine, joints: np.ndarray, rate: float) -> np.ndarray:
    """(N, 3): the worst joint's |v|/V, |a|/A, |j|/J at each sample, the maximum over the joints
    of :func:`limit_ratio_series` (the same numbers) without its (N, 3, n_joints) array."""
    limits = machine.limit_table()
    return by_chunks(lambda rows: max_last(_limit_ratios(limits, rows, rate)), joints, margin=3)


def leading_limit_ratios(machine: Machine, joints: np.ndarray, rate: float, count: int) -> np.ndarray:
    """(count, 3, n_joints): the first ``count`` rows of :func:`limit_ratio_series`, from the
    joints they depend on alone (a difference spans at most the three samples after a row)."""
    return limit_ratio_series(machine, joints[:count + 3], rate)[:count]


def _limit_ratios(limits: np.ndarray, joints: np.ndarray, rate: float) -> np.ndarray:
    """:func:`limit_ratio_series` of ``joints`` with the limit table ``limits`` (n_joints, 3)."""
    n = len(joints)
    out = np.zeros((n, 3, joints.shape[1]))
    for order, deriv in enumerate(joint_derivatives(joints, rate)):
        if len(deriv) == 0:
            continue
        lo = (order + 2) // 2
        out[lo:lo + len(deriv), order] = np.abs(deriv) / limits[:, order]
    return out


@dataclass(frozen=True)
class LimitPeak:
    """Peak of one quantity of one joint: value (internal units), ratio to the limit, sample."""

    joint: str
    quantity: str
    value: float
    ratio: float
    index: int


QUANTITIES = ("velocity", "acceleration", "jerk")


class BackwardDifferences:
    """Backward differences of joint samples fed in consecutive blocks, at the servo rate: for
    each new sample its velocity, acceleration and jerk (per s^k, the joints' own units), NaN
    where no earlier sample exists; a tail of the last samples carries them across block seams."""

    def __init__(self, n_joints: int, rate: float, orders: int = 3) -> None:
        self.rate, self.orders = rate, orders
        self._tail = np.empty((0, n_joints))

    def add(self, joints: np.ndarray) -> list[np.ndarray]:
        """[(N, n) first difference, second, ...] for the N new samples of ``joints``."""
        both = np.concatenate([self._tail, joints])
        h, out, d = len(self._tail), [], both
        for order in range(1, self.orders + 1):
            d = np.diff(d, axis=0) * self.rate
            values = np.full(joints.shape, np.nan)
            keep = d[max(h - order, 0):]  # differences ending at a new sample
            if len(keep):
                values[len(joints) - len(keep):] = keep
            out.append(values)
        self._tail = both[-self.orders:]
        return out


class JointPeaks:
    """Peak |velocity|, |acceleration|, |jerk| ratio to its limit of every joint over a trajectory
    fed in consecutive chunks (memory bounded by a chunk): finite differences run across the
    chunk seams, each assigned to its middle sample (as :func:`limit_ratio_series`), so the
    peaks equal those of the whole trajectory at once. ``ratio``, ``t`` (s) and ``line`` are
    (n_joints, 3) arrays: the worst ratio of each joint and quantity, when and on which line.
    """

    def __init__(self, machine: Machine, rate: float) -> None:
        n = len(machine.joints)
        self.limits, self.rate = machine.limit_table(), rate
        self.ratio = np.full((n, 3), -1.0)
        self.t = np.zeros((n, 3))
        self.line = np.zeros((n, 3), dtype=int)
        self._joints, self._t, self._line = np.empty((0, n)), np.empty(0), np.empty(0, dtype=int)

    def add(self, t: np.ndarray, joints: np.ndarray, line: np.ndarray | None = None) -> None:
        """Consecutive samples: times (s), joints (internal units) and program lines (optional)."""
        line = np.zeros(len(t), dtype=int) if line is None else line
        h = len(self._t)
        all_joints = np.concatenate([self._joints, joints])
        all_t, all_line = np.concatenate([self._t, t]), np.concatenate([self._line, line])
        cols = np.arange(all_joints.shape[1])
        for q, deriv in enumerate(joint_derivatives(all_joints, self.rate)):
            begin = max(h - (q + 1), 0)  # the differences that reach a new sample
            ratio = np.abs(deriv[begin:]) / self.limits[:, q]
            if not len(ratio):
                continue
            best = np.argmax(ratio, axis=0)
            value = ratio[best, cols]
            at = begin + best + (q + 2) // 2
            better = value > self.ratio[:, q]
            self.ratio[:, q] = np.where(better, value, self.ratio[:, q])
            self.t[:, q] = np.where(better, all_t[at], self.t[:, q])
            self.line[:, q] = np.where(better, all_line[at], self.line[:, q])
        self._joints, self._t, self._line = all_joints[-3:], all_t[-3:], all_line[-3:]


def limit_peaks(machine: Machine, joints: np.ndarray, rate: float) -> list[LimitPeak]:
    """Peak |velocity|, |acceleration|, |jerk| of every joint with its ratio to the limit."""
    series = limit_ratio_series(machine, joints, rate)
    limits = machine.limit_table()
    peaks = []
    for j, name in enumerate(machine.joint_names):
        for q, quantity in enumerate(QUANTITIES):
            idx = int(np.argmax(series[:, q, j]))
            ratio = float(series[idx, q, j])
            peaks.append(LimitPeak(name, quantity, ratio * limits[j, q], ratio, idx))
    return peaks


def _candidate_pairs(first: np.ndarray, stop: np.ndarray, move_count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sample, segment) pairs: the moves under way at each sample and the last completed one."""
    lo = np.clip(first - 1, 0, move_count - 1)
    hi = np.clip(np.maximum(stop, lo + 1), 1, move_count)
    counts = hi - lo
    sample = np.repeat(np.arange(len(first)), counts)
    segment = np.repeat(lo, counts) + np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return sample, segment, np.cumsum(counts) - counts


def segment_projection(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter s in [0, 1] of the nearest point of segments a-b (N,3) to ``points``, and distance."""
    d = b - a
    length2 = row_dot(d, d)
    s = np.where(length2 > 0, row_dot(points - a, d) / np.where(length2 > 0, length2, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    return s, row_norm(points - (a + s[:, None] * d))


def arc_angle(axis: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Angle (rad) of each tool axis (N, 3) to the great-circle arc from ``start`` to ``end``
    (N, 3 unit vectors): the axes a turn in place programs. Its Q path runs on the chord, so the
    tool axis (Q - P) / |Q - P| runs on the arc; the angle is the axis's height over the arc's
    plane where it lies over the arc, else the angle to the nearer end."""
    normal = cross_rows(start, end)
    size = row_norm(normal)
    unit_normal = normal / np.where(size > 0, size, 1.0)[:, None]
    u = unit_rows(axis)
    height = row_dot(u, unit_normal)
    flat = u - height[:, None] * unit_normal
    over = (size > 1e-12) & (row_dot(cross_rows(start, flat), unit_normal) >= 0) & \
        (row_dot(cross_rows(flat, end), unit_normal) >= 0)
    ends = np.minimum(angle_between(u, start), angle_between(u, end))
    return np.where(over, np.arctan2(np.abs(height), row_norm(flat)), ends)


def angle_between(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle (rad) between rows of u and v, accurate for small angles."""
    u, v = unit_rows(u), unit_rows(v)
    return np.arctan2(row_norm(cross_rows(u, v)), row_dot(u, v))


PATH_TIE = 1e-9  # mm: segments this much farther from a sample than the nearest tie with it


def path_errors(tip: np.ndarray, axis: np.ndarray, way_tip: np.ndarray, way_axis: np.ndarray,
                first: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tool-tip deviation (mm) from the programmed polyline and tool-axis deviation (rad).

    Candidates for each sample are the moves ``[first - 1, stop)`` (see
    :func:`fircnc.trajectory.active_range`). The axis is compared with the programmed axis
    interpolated along the nearest move at the nearest point, ``(1 - s) O_k + s O_k+1``
    (orientation-only moves: the angle to the arc their axis programs, :func:`arc_angle`); of
    segments as near as the nearest (within ``PATH_TIE``) the one whose angle is smallest.
    Returns both errors and the segment.
    """
    sample, seg, group = _candidate_pairs(first, stop, len(way_tip) - 1)
    return pair_errors(tip, axis, way_tip, way_axis, sample, seg, group, len(first))


def pair_errors(tip: np.ndarray, axis: np.ndarray, way_tip: np.ndarray, way_axis: np.ndarray,
                sample: np.ndarray, seg: np.ndarray, group: np.ndarray, count: int, in_order: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`path_errors` over given (sample, segment) pairs: ``sample`` (P, sorted, each of the
    ``count`` samples present), ``seg`` (P) the move of each pair, ``group`` (count) where each
    sample's pairs begin; not ``in_order``: a sample's segments come in any order (of equals the
    first segment is still taken)."""
    chord = np.diff(way_tip, axis=0)  # per move, gathered per pair below
    length2 = row_dot(chord, chord)
    inverse = np.where(length2 > 0, 1.0 / np.where(length2 > 0, length2, 1.0), 0.0)
    rel = tip[sample] - way_tip[seg]
    d = chord[seg]
    s = np.clip(row_dot(rel, d) * inverse[seg], 0.0, 1.0)
    dist = row_norm(rel - s[:, None] * d)
    nearest = np.minimum.reduceat(dist, group)  # each sample's distance to the path
    # of the segments that near (ties within PATH_TIE mm: a retract and the turn in place at its
    # end, evaluated with rounding) the one with the smaller angle: only those pairs need the angle
    near = dist <= nearest[sample] + PATH_TIE
    sample, seg, s, dist = sample[near], seg[near], s[near], dist[near]
    if not in_order:
        order = np.lexsort((seg, sample))
        sample, seg, s, dist = sample[order], seg[order], s[order], dist[order]
    programmed = (1.0 - s)[:, None] * way_axis[seg] + s[:, None] * way_axis[seg + 1]
    ang = angle_between(axis[sample], programmed)
    turn = length2[seg] <= 1e-18
    if turn.any():
        ang[turn] = arc_angle(axis[sample[turn]], way_axis[seg[turn]], way_axis[seg[turn] + 1])
    _, best = nearest_pairs(sample, dist, ang, count)
    return nearest, ang[best], seg[best]


def nearest_pairs(owner: np.ndarray, dist: np.ndarray, ang: np.ndarray,
                  count: int) -> tuple[np.ndarray, np.ndarray]:
    """Of (sample, candidate) pairs grouped by sample (``owner`` (P) sorted, every one of the
    ``count`` samples present), each sample's smallest distance (mm) and the index of its pair
    with the smallest angle among those within ``PATH_TIE`` of it (the first of equals)."""
    starts = np.concatenate([[True], owner[1:] != owner[:-1]])
    each = np.cumsum(starts) - 1
    nearest = np.minimum.reduceat(dist, np.flatnonzero(starts))
    tied = np.where(dist <= nearest[each] + PATH_TIE, ang, np.inf)
    smallest = np.minimum.reduceat(tied, np.flatnonzero(starts))
    best = np.full(count, -1)
    pick = tied <= smallest[each]
    best[owner[pick][::-1]] = np.flatnonzero(pick)[::-1]
    return nearest, best
