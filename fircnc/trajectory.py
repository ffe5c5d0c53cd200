"""The planned motion in closed form, and its samples at the servo rate.

A :class:`Plan` is a train of velocity pulses, one per move, on the 6-D path (P, Q) passed
through a FIR chain. Its pose at any time is the waypoint of the last completed prefix of
moves plus the fractions of the moves still under way (method notes, "Closed form"): exact,
no drift, and the last sample is exactly on the last waypoint. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fircnc.fir import FirChain, chain_pulse_fraction
from fircnc.kinematics import BRIDGE_STENCIL, forward_kinematics, inverse_kinematics, solved_with_lookahead
from fircnc.machine import Machine
from fircnc.rows import true_runs, unit_rows

BLOCK = 16384  # samples evaluated at once: bounds the memory of the (sample, move) pairs


@dataclass(frozen=True)
class Plan:
    """Timing of the velocity pulses.

    ``waypoints`` (K+1, 6): P and Q = P + H O in mm. Per move (K): pulse ``start`` and
    duration ``pulse`` in s. ``overlap`` (K-1): the overlapping time T_k of each corner, s.
    ``lines`` (K): program line of each move. ``programmed_feed`` (K) mm/s (nan: rapid or G93).
    ``delays`` (K, n) s: the filter delays of each move where some move has its own (a
    rest-to-rest move, see :func:`~fircnc.fir.rest_to_rest_widths`); None: ``fir`` for all.
    """

    waypoints: np.ndarray
    start: np.ndarray
    pulse: np.ndarray
    overlap: np.ndarray
    fir: FirChain
    tool_offset: float
    lines: np.ndarray
    programmed_feed: np.ndarray
    delays: np.ndarray | None = None

    @property
    def move_delays(self) -> np.ndarray:
        """(K, n) filter delays of each move, s."""
        return np.tile(np.array(self.fir.delays), (len(self.pulse), 1)) if self.delays is None else self.delays

    @property
    def total_delay(self) -> np.ndarray:
        """Td of each move (K), s: the time its filtered motion lasts beyond its pulse."""
        if self.delays is None:
            return np.full(len(self.pulse), self.fir.total_delay)
        return self.delays.sum(axis=1)

    @property
    def displacement(self) -> np.ndarray:
        """(K, 6) displacement of each move on P and Q, mm."""
        return np.diff(self.waypoints, axis=0)

    @property
    def tip_length(self) -> np.ndarray:
        return np.linalg.norm(self.displacement[:, :3], axis=1)

    @property
    def feed(self) -> np.ndarray:
        """Planned P-path feed of each move (pulse height), mm/s: Fp = Lp / Tv."""
        return self.tip_length / self.pulse

    @property
    def axis_feed(self) -> np.ndarray:
        """Planned Q-path feed, synchronised with P: Fq = Lq / Tv (= Fp Lq / Lp), mm/s."""
        return np.linalg.norm(self.displacement[:, 3:], axis=1) / self.pulse

    @property
    def end(self) -> np.ndarray:
        """Time each move's filtered motion is complete: start + Tv + Td, s."""
        return self.start + self.pulse + self.total_delay

    @property
    def duration(self) -> float:
        """Cycle time, s."""
        return float(self.end.max()) if len(self.end) else 0.0

    def blend_midpoints(self) -> np.ndarray:
        """Time of the middle of each corner blend, s: next pulse start + T_k / 2."""
        return self.start[1:] + 0.5 * self.overlap


def layout(pulse: np.ndarray, overlap: np.ndarray, dwell: np.ndarray, total_delay: float | np.ndarray) -> np.ndarray:
    """Pulse start times: s_{k+1} = s_k + Tv_k + Td - T_k + dwell_k (T_k = Td - T_dwell); ``total_delay``
    Td is one for all moves or one per move (K: a move with its own filters is followed by an exact stop)."""
    total_delay = np.broadcast_to(np.asarray(total_delay, dtype=float), pulse.shape)[:-1]
    gaps = pulse[:-1] + total_delay - overlap + dwell[:-1]
    return np.concatenate([[0.0], np.cumsum(gaps)])


def evaluate(plan: Plan, t: np.ndarray, derivative: int = 0) -> np.ndarray:
    """Pose (N, 6: P then Q, mm) or its time derivative (mm/s^d) at times ``t`` (s)."""
    t = np.asarray(t, dtype=float)
    out = np.empty((len(t), plan.waypoints.shape[1]))
    for lo in range(0, len(t), BLOCK):
        out[lo:lo + BLOCK] = _evaluate_block(plan, t[lo:lo + BLOCK], derivative)
    return out


def active_range(plan: Plan, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each time, moves [first, stop) may be under way; all before ``first`` are complete."""
    prefix_end = np.maximum.accumulate(plan.end)
    first = np.searchsorted(prefix_end, t, side="right")
    stop = np.searchsorted(plan.start, t, side="right")
    return first, np.maximum(stop, first)


def _evaluate_block(plan: Plan, t: np.ndarray, derivative: int) -> np.ndarray:
    first, stop = active_range(plan, t)
    counts = stop - first
    sample = np.repeat(np.arange(len(t)), counts)
    offset = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    move = np.repeat(first, counts) + offset
    if plan.delays is None:
        frac = plan.fir.pulse_fraction(t[sample] - plan.start[move], plan.pulse[move], derivative)
    else:
        frac = chain_pulse_fraction(t[sample] - plan.start[move], plan.pulse[move], plan.delays[move], derivative)
    disp = plan.displacement
    if derivative == 0:
        out = plan.waypoints[np.minimum(first, len(plan.waypoints) - 1)].copy()
    else:
        out = np.zeros((len(t), disp.shape[1]))
    for c in range(disp.shape[1]):
        out[:, c] += np.bincount(sample, weights=disp[move, c] * frac, minlength=len(t))
    return out


@dataclass(frozen=True)
class Trajectory:
    """Samples of a plan at the servo rate.

    ``t`` (N) s; ``tip`` (N,3) mm and ``axis`` (N,3) unit, workpiece frame, as the machine moves
    them (forward kinematics of ``joints``); ``joints`` (N,5) in internal units (mm, rad),
    columns in ``joint_names`` order; ``bridged`` (N) where the free axis near a singularity was
    bridged (None: not recorded).
    """

    t: np.ndarray
    tip: np.ndarray
    axis: np.ndarray
    joints: np.ndarray
    joint_names: tuple[str, ...]
    rate: float
    bridged: np.ndarray | None = None


def first_tick_at(time: float, rate: float) -> int:
    """Index of the first servo tick at or after ``time`` (s), forgiving rounding."""
    return int(np.ceil(time * rate - 1e-9))


def sample_times(duration: float, rate: float, first_tick: int = 0) -> np.ndarray:
    """Servo ticks i / rate from ``first_tick`` through the first tick at or after ``duration``."""
    count = first_tick_at(duration, rate) + 1
    return np.arange(first_tick, max(count, first_tick + 1)) / rate


def poses(plan: Plan, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool tip (N,3) and unit tool axis (N,3) at times ``t``: O = (Q - P) / |Q - P|, Eq. (8)."""
    pq = evaluate(plan, t)
    tip = pq[:, :3]
    axis = pq[:, 3:] - tip
    return tip, unit_rows(axis)


def sample(plan: Plan, machine: Machine, rate: float, singular_cone: float = 0.0, first_tick: int = 0,
           history: np.ndarray | None = None, start_joints: np.ndarray | None = None,
           lookahead: tuple[np.ndarray, np.ndarray] | None = None) -> Trajectory:
    """Sample a plan at ``rate`` Hz from tick ``first_tick`` on and solve the inverse kinematics.

    ``history`` (h, n_joints): joints already emitted at the first h ticks; the motion continues
    from them (same solution branch and turns) and keeps them exactly;
    else the solution starts nearest ``start_joints``. ``lookahead``: tool tips and axes (M, 3
    each) of the path after the plan's end, solved with its samples so that their solution is
    chosen within the ranges for that path too (dropped where it leaves the rotary axes' reach).
    The tool pose recorded is the machine's (forward kinematics of the joints) where the free
    axis near a singularity was bridged (within ``singular_cone`` rad), else the planned one.
    """
    t = sample_times(plan.duration, rate, first_tick)
    tip, axis = poses(plan, t)
    joints, bridged = solved_with_lookahead(machine, tip, axis, lookahead, singular_cone=singular_cone,
                                            history=history, start=start_joints, return_bridged=True)
    joints, bridged = joints[:len(t)], bridged[:len(t)]
    if bridged.any():
        tip, axis = tip.copy(), axis.copy()
        tip[bridged], axis[bridged] = forward_kinematics(machine, joints[bridged])
    return Trajectory(t, tip, axis, joints, machine.joint_names, rate, bridged)


RESAMPLE_MARGIN = max(3, BRIDGE_STENCIL)  # samples recomputed on each side of a changed stretch: a jerk
# difference's reach, and a bridge along the tool path's, whose edge derivatives come from the samples beside it
RESAMPLE_JOIN = 256  # fresh stretches closer than this are solved as one (fewer, larger solves)


def dilate(mask: np.ndarray, reach: int) -> np.ndarray:
    """The mask grown by ``reach`` entries on each side (samples, or moves)."""
    out = mask.copy()
    for k in range(1, reach + 1):
        out[k:] |= mask[:-k]
        out[:-k] |= mask[k:]
    return out


def resample(old_plan: Plan, old: Trajectory, plan: Plan, machine: Machine, rate: float, singular_cone: float,
             first_tick: int, history: np.ndarray | None,
             old_range: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[Trajectory, np.ndarray] | None:
    """The samples of ``plan`` from tick ``first_tick`` (as :func:`sample`), reusing those of
    ``old`` (``old_plan`` sampled from the same tick) wherever the motion is the same.

    A sample is reused where every move that may be under way at it (and at the old sample) has
    the same pulse and filters in both plans and the same shift of its start, a whole number of
    ticks: then the two samples are the same instant of the same motion. The others, with
    :data:`RESAMPLE_MARGIN` samples on each side and the whole of any bridged run they touch, are
    evaluated and solved afresh, continuing the joints before them. ``history`` (h, n_joints):
    the joints already emitted at the first h ticks, as for :func:`sample`; those samples are never
    solved again (``old`` holds them). Returns the samples and, per sample, the index of the old
    sample it reuses (-1: computed); None where that cannot be done exactly (the plans' ticks do
    not line up, a changed stretch at the very start, a joint turn that does not join up).
    ``old_range``: :func:`active_range` of ``old_plan`` at ``old.t``, where already known.
    """
    t = sample_times(plan.duration, rate, first_tick)
    moves = len(plan.pulse)
    if len(old_plan.pulse) != moves or old.bridged is None or len(t) < 2 * RESAMPLE_MARGIN + 2:
        return None
    ticks = (plan.start - old_plan.start) * rate
    shift = np.rint(ticks)
    same = (np.abs(ticks - shift) < 1e-6) & (plan.pulse == old_plan.pulse) & \
        np.all(plan.move_delays == old_plan.move_delays, axis=1)
    first, stop = active_range(plan, t)
    lo = np.minimum(first, moves - 1)
    hi = np.maximum(stop, lo + 1)
    differ = np.concatenate([[0], np.cumsum(~same)])
    jumps = np.concatenate([[0, 0], np.cumsum(shift[1:] != shift[:-1])])  # jumps[k + 1]: changes up to move k
    source = np.arange(len(t)) - shift[lo].astype(int)
    reuse = (differ[hi] == differ[lo]) & (jumps[hi] == jumps[lo + 1]) & (source >= 0) & (source < len(old.t))
    at = np.clip(source, 0, len(old.t) - 1)
    old_first, old_stop = active_range(old_plan, old.t[at]) if old_range is None else (old_range[0][at],
                                                                                         old_range[1][at])
    reuse &= (old_first == first) & (old_stop == stop)
    fresh = dilate(~reuse, RESAMPLE_MARGIN)
    old_bridged = np.where(reuse, old.bridged[at], False)
    for _ in range(8):  # a fresh stretch takes in, with its margin, the whole bridged run it comes near
        near = old_bridged & ~fresh & dilate(fresh, RESAMPLE_MARGIN + 1)
        if not near.any():
            break
        for a, b in true_runs(old_bridged & ~fresh):
            if near[a:b].any():
                fresh[a:b] = True
        fresh = dilate(fresh, RESAMPLE_MARGIN)
    else:
        return None
    for a, b in true_runs(~fresh):
        if 0 < a and b < len(t) and b - a < RESAMPLE_JOIN and not old_bridged[a:b].any():
            fresh[a:b] = True
    h = 0 if history is None else len(history)
    if fresh[:h].any() and not np.array_equal(old.joints[:h], history):
        return None  # the old samples must hold the emitted ones
    fresh[:h] = False  # already emitted: the motion continues from them
    if fresh.all() or not fresh.any():
        return None
    tip = np.empty((len(t), 3))
    axis = np.empty((len(t), 3))
    joints = np.empty((len(t), old.joints.shape[1]))
    bridged = np.zeros(len(t), dtype=bool)
    kept = ~fresh
    tip[kept], axis[kept] = old.tip[source[kept]], old.axis[source[kept]]
    joints[kept], bridged[kept] = old.joints[source[kept]], old.bridged[source[kept]]
    new_tip, new_axis = poses(plan, t[fresh])
    tip[fresh], axis[fresh] = new_tip, new_axis
    for a, b in true_runs(fresh):
        if a < RESAMPLE_MARGIN or (bridged[a - 1] and a > h):
            return None  # a changed stretch at the very start, or one that would cut a bridged run
        before = joints[a - RESAMPLE_MARGIN:a]
        pad_tip, pad_axis = tip[a - RESAMPLE_MARGIN:a], axis[a - RESAMPLE_MARGIN:a]
        q, run_bridged = inverse_kinematics(machine, np.concatenate([pad_tip, tip[a:b]]),
                                            np.concatenate([pad_axis, axis[a:b]]), singular_cone=singular_cone,
                                            history=before, return_bridged=True)
        joints[a:b], bridged[a:b] = q[len(before):], run_bridged[len(before):]
        if b < len(t) and (bridged[max(b - RESAMPLE_MARGIN, a):b].any() or bridged[b]):
            return None  # a bridge must end inside the stretch, as it would in one solve
        if b < len(t):  # the fresh stretch must join the reused motion after it on the same turn
            step = np.abs(joints[b] - joints[b - 1])
            if np.any(step[machine.rotary_mask] > 0.5):
                return None
    if bridged[fresh].any():
        tip, axis = tip.copy(), axis.copy()
        rows = fresh & bridged
        tip[rows], axis[rows] = forward_kinematics(machine, joints[rows])
    return Trajectory(t, tip, axis, joints, machine.joint_names, rate, bridged), np.where(fresh, -1, source)
