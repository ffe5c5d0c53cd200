"""The FIR corner-smoothing planner of a window of moves: pulses timed at the corners
(:mod:`fircnc.corners`, Eqs. 9, 12-13) on feeds scaled to the joint limits
(:mod:`fircnc.feed_scaling`, Eqs. 14-15), then measured and repaired.

Data flow: :class:`~fircnc.gcode.Program` -> waypoints on P and Q -> pulse durations scaled to
the joint limits -> overlapping times at the corners -> :class:`~fircnc.trajectory.Plan`,
then measured on its servo-rate samples and repaired locally until every sample is within the
tolerances and the joint limits. Units: mm, s, rad. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from fircnc.errors import FircncError
from fircnc.fir import ONE_FILTER, FirChain, rest_to_rest_widths
from fircnc.gcode import Program
from fircnc import repair
from fircnc.corners import corner_overlaps
from fircnc.feed_scaling import (LIMIT_MARGIN, TIME_SCALING_ORDER, box_products, feed_scale_step, move_limit_ratios,
                                 near_groups, observed_order, rest_to_rest_ratios, rest_to_rest_step,
                                 sampled_rest_to_rest_ratios, sequence_ratios)
from fircnc.kinematics import TWO_PI, UnreachableError, jump_from_history, rotary_solutions
from fircnc.machine import MAX_SERVO_RATE, Machine
from fircnc.pole_turns import TURN_GAIN, pole_turn_costs
from fircnc.move_peaks import JointPolynomials, joint_polynomials, polynomial_peaks
from fircnc.measure import limit_ratio_series, path_errors, worst_limit_ratios
from fircnc.rows import max_last, max_rows
from fircnc.trajectory import (Plan, Trajectory, active_range, dilate, first_tick_at, layout, resample, sample,
                               sample_times)

_TINY = 1e-9
SINGULAR_CONE_SHARE = 0.5  # of the orientation tolerance: the cone where a free axis is bridged
RANGE_SLACK = 1e-9  # rad or mm: a joint this far past its range end is in it (rounding)
RANGE_SHRINK = 0.5  # the overlap factor of a blended corner near a sample past a joint's range end
FEED_STEPS, BISECT_STEPS = 80, 30  # exact-stop feed scaling: steps in all, and those that may speed up
CLOSE_ENOUGH = 0.97  # a move measured feasible at this share of its limits is not sped up further
BRACKET_WIDTH = 1.03  # nor one whose scale is known this closely (fastest over vs slowest within)
EXACT_STOP_AIM = 0.999  # a rest-to-rest move over a limit is slowed to this ratio: finite differences
# at the servo rate depend on where the ticks fall on the pulses, which shifts with earlier moves' feeds
SEQUENCE_AIM = 0.995  # the aim of a move once measured over in sequence though within on its own
STALL_STEP = 1.05  # the largest step of a move whose ratios do not answer its slow-downs
DWELL_STRETCH = (1.5, 2.25)  # longer turns at rest tried, in turn, where a window does not plan with them
STALLS_ALONE = 2  # exact-stop steps a move near a singularity measured alone may not answer: then in sequence
STALLS_OVER = 2.0  # (those steps count where its worst ratio is over this)
WEAK_FROM = 10  # exact-stop steps after which a move whose ratios answer weakly takes the step they ask for
LARGEST_STEP = 8.0  # the largest slow-down of one exact-stop step: a few steps reach any feed
SHAPE_STEPS = 8  # exact-stop steps in which a rest-to-rest move's own filters are chosen again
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
                    fir_delays=c.fir_delays, servo_rate=c.servo_rate, tool_offset=c.tool_offset)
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
class FixedPrefix:
    """The committed start of a window (see :mod:`fircnc.engine`).

    Its first L >= 1 moves keep ``pulse`` (L, s), ``scale`` (L) and the corners between them
    ``overlap`` (L-1, s); corner L-1, to the first new move, is free. ``origin`` is the global
    start time of the first move (s); samples from ``check_from`` (s) on are the window's own;
    ``history`` (h, n_joints) holds the joints already emitted at the h ticks just before it;
    ``delays`` (L, n) s the filters of each committed move (None: the chain's for all);
    ``lead_tip`` mm and ``lead_axis`` (3 each) the waypoint before the window's first (None at
    the program's start): a sample's tool tip is measured against the move from it too, as the
    window before measured it (its nearest point may lie on a move already complete).
    """

    pulse: np.ndarray
    overlap: np.ndarray
    scale: np.ndarray
    origin: float
    check_from: float
    history: np.ndarray
    delays: np.ndarray | None = None
    lead_tip: np.ndarray | None = None
    lead_axis: np.ndarray | None = None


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


@dataclass(frozen=True)
class _Window:
    """What the planning steps of one window share: its program and machine, FIR chain, P/Q
    waypoints, programmed pulses (s), committed prefix, free-move mask and singular cone (rad).

    ``filter_share`` (K, n): for a move with its own filters (rest to rest, see
    :func:`~fircnc.fir.rest_to_rest_widths`) their delays per second of its pulse, so that a
    feed scale stretches the whole motion in time (Eq. 14); NaN rows use the chain ``fir``.
    Own filters are never shorter than ``min_delay`` s. ``shrinkable``: a plan over the sample
    budget raises :class:`WindowTooLong` (the engine plans fewer moves). Not ``patient``: a move
    whose ratio does not answer the exact-stop feed scaling raises :class:`FeedUnanswered`; a
    move of the mask ``crawl_moves`` it slows over :data:`CRAWL_SCALE` times in a long plan raises
    :class:`FeedCrawl`. ``lookahead``: the tool path after the window (tips and axes), solved
    with its samples where the engine found that it changes their choice of solution
    (:func:`~fircnc.trajectory.sample`; the samples are then never reused from an earlier pass).
    """

    program: Program
    machine: Machine
    options: PlanOptions
    fir: FirChain
    way: np.ndarray
    base_pulse: np.ndarray
    fixed: FixedPrefix | None
    free_move: np.ndarray
    cone: float
    filter_share: np.ndarray | None = None
    min_delay: float = 0.0
    shrinkable: bool = True
    patient: bool = True
    crawl_moves: np.ndarray | None = None
    lookahead: tuple[np.ndarray, np.ndarray] | None = None

    def delays(self, pulse: np.ndarray) -> np.ndarray | None:
        """(K, n) filter delays (s) of each move at pulses ``pulse`` (s); None: the chain's for all."""
        committed = None if self.fixed is None else self.fixed.delays
        if self.filter_share is None and committed is None:
            return None
        out = np.tile(np.array(self.fir.delays), (len(pulse), 1))
        if self.filter_share is not None:
            own = ~np.isnan(self.filter_share[:, 0])
            out[own] = np.maximum(self.filter_share[own] * pulse[own, None], self.min_delay)
        if committed is not None:
            out[:len(committed)] = committed
        return out

    def pulses(self, scale: np.ndarray) -> np.ndarray:
        """Pulse durations (s) at feed scale ``scale``; committed moves keep theirs."""
        out = self.base_pulse * scale
        if self.fixed is not None:
            out[:len(self.fixed.pulse)] = self.fixed.pulse
        return out

    def total_delay(self, pulse: np.ndarray) -> np.ndarray:
        """(K) Td of each move (s) at pulses ``pulse`` (s)."""
        delays = self.delays(pulse)
        return np.full(len(pulse), self.fir.total_delay) if delays is None else delays.sum(axis=1)

    def make_plan(self, pulse: np.ndarray, overlap: np.ndarray, at: float, previous: Plan | None = None) -> Plan:
        """The plan of pulses ``pulse`` (s) and overlaps ``overlap`` (s) from time ``at`` (s).

        With ``previous`` (a plan of the same moves), each gap between pulse starts that differs
        from its gap there grows by under a servo tick (its overlap shrinks by that; an exact
        stop waits), so the moves after it shift by whole ticks and the samples of the unchanged
        stretches line up with the previous plan's (:func:`~fircnc.trajectory.resample`)."""
        program = self.program
        delays = self.delays(pulse)
        td = np.full(len(pulse), self.fir.total_delay) if delays is None else delays.sum(axis=1)
        if delays is not None:  # a blend never starts the next pulse before the earlier one ends
            overlap = np.minimum(overlap, td[:-1])
        if previous is not None and len(previous.pulse) == len(pulse) and len(pulse) > 1:
            rate = self.options.servo_rate
            change = (pulse[:-1] + td[:-1] - overlap + program.dwell[:-1] - np.diff(previous.start)) * rate
            overlap = overlap - np.where(np.abs(change) < 1e-6, 0.0, np.ceil(change - 1e-6) - change) / rate
        return Plan(self.way, at + layout(pulse, overlap, program.dwell, td), pulse, overlap,
                    self.fir, self.options.tool_offset, program.move_lines, program.feed, delays)

    def path_errors(self, tip: np.ndarray, axis: np.ndarray, first: np.ndarray,
                    stop: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`~fircnc.measure.path_errors` of samples on the window's path, with the move
        into its first waypoint from the committed one before it where there is one (the
        nearest move is then counted as the window's first)."""
        program, fixed = self.program, self.fixed
        if fixed is None or fixed.lead_tip is None:
            return path_errors(tip, axis, program.tip, program.axis, first, stop)
        tip_err, axis_err, nearest = path_errors(tip, axis, np.vstack([fixed.lead_tip, program.tip]),
                                                 np.vstack([fixed.lead_axis, program.axis]), first + 1, stop + 1)
        return tip_err, axis_err, np.maximum(nearest - 1, 0)

    def measure(self, plan: Plan, scale: np.ndarray, tick: int, past: np.ndarray | None, near: np.ndarray | None,
                previous: "_Measured | None" = None) -> "_Measured":
        """Sample ``plan`` (:meth:`run`) and measure each sample's tool-tip and tool-axis errors;
        with ``previous`` (the measured plan it was made from, :meth:`make_plan`), the samples and
        errors of the unchanged stretches are taken over from it. A plan too slow to sample is
        refused first (:meth:`guard`), whichever way it is sampled."""
        reused = None
        if previous is not None and self.lookahead is None:
            self.guard(plan, scale)  # (a feed scaled 10^10 x: 44 trillion ticks to resample)
            try:
                reused = resample(previous.plan, previous.trajectory, plan, self.machine, self.options.servo_rate,
                                  self.cone, tick, past, (previous.first, previous.stop))
            except UnreachableError:
                reused = None  # the full run names the line
        if reused is not None:
            self.continues(reused[0], past)
        if reused is None:
            traj = self.run(plan, scale, tick, past, near)
            first, stop = active_range(plan, traj.t)
            tip_err, axis_err, nearest = self.path_errors(traj.tip, traj.axis, first, stop)
            return _Measured(plan, traj, first, stop, tip_err, axis_err, nearest)
        traj, source = reused
        first, stop = active_range(plan, traj.t)
        fresh = source < 0
        tip_err, axis_err, nearest = (np.empty(len(traj.t)), np.empty(len(traj.t)),
                                      np.empty(len(traj.t), dtype=previous.nearest.dtype))
        if fresh.any():
            tip_err[fresh], axis_err[fresh], nearest[fresh] = self.path_errors(traj.tip[fresh], traj.axis[fresh],
                                                                               first[fresh], stop[fresh])
        kept = source[~fresh]
        tip_err[~fresh], axis_err[~fresh] = previous.tip_err[kept], previous.axis_err[kept]
        nearest[~fresh] = previous.nearest[kept]
        return _Measured(plan, traj, first, stop, tip_err, axis_err, nearest)

    def run(self, plan: Plan, scale: np.ndarray, tick: int = 0, past: np.ndarray | None = None,
            near: np.ndarray | None = None) -> Trajectory:
        """Sample ``plan`` with inverse kinematics; a plan too slow to sample (:meth:`guard`), or
        one leaving the rotary axes' reach, is a one-line error naming the program line."""
        program, rate = self.program, self.options.servo_rate
        self.guard(plan, scale)
        try:
            traj = sample(plan, self.machine, rate, singular_cone=self.cone, first_tick=tick, history=past,
                          start_joints=near, lookahead=self.lookahead)
        except UnreachableError as exc:
            when = sample_times(plan.duration, rate, tick)[exc.index:exc.index + 1]
            first, _ = active_range(plan, when)
            line = int(plan.lines[min(int(first[0]), program.move_count - 1)])
            raise _leaves_reach(exc, program, line) from None
        self.continues(traj, past)
        return traj

    def continues(self, traj: Trajectory, past: np.ndarray | None) -> None:
        """A :class:`StuckSeam` where the joints of ``traj`` jump from the committed ones ``past``:
        no solution goes on from the last window's within the rotary ranges over this window
        (:func:`~fircnc.kinematics.jump_from_history`), which no repair of its feeds can mend
        (the engine plans the last window again, longer, to choose its solution for both)."""
        jump = jump_from_history(self.machine, traj.joints, past)
        if jump is None:
            return
        column, step = jump
        joint = self.machine.joints[column]
        low, high = self.machine.ranges()
        frozen = 0 if self.fixed is None else len(self.fixed.pulse)
        within = f"within its range {np.degrees(low[column]):g}..{np.degrees(high[column]):g} deg" \
            if np.isfinite(low[column]) or np.isfinite(high[column]) else "on its solution"
        raise StuckSeam(f"joint {joint.name} cannot continue the last planning window's motion {within} (it would "
                        f"jump {np.degrees(step):.0f} deg; try a larger --window)", self.program.source,
                        int(self.program.move_lines[min(frozen, self.program.move_count - 1)]))

    def ticks(self, plan: Plan) -> float:
        """Servo ticks ``plan`` lasts from its first move's start."""
        return (plan.duration - plan.start[0]) * self.options.servo_rate

    def guard(self, plan: Plan, scale: np.ndarray) -> None:
        """Before ``plan`` (at feed scale ``scale``) is sampled: over ``window_samples`` ticks a
        shrinkable window raises :class:`WindowTooLong`; over :data:`HARD_SAMPLE_LIMIT` budgets any
        window is a one-line error."""
        program, rate = self.program, self.options.servo_rate
        budget = self.options.window_samples
        ticks = self.ticks(plan)
        frozen = 0 if self.fixed is None else len(self.fixed.pulse)
        if ticks > budget and self.shrinkable and program.move_count - frozen > 1:
            fit = int(((plan.end[frozen:] - plan.start[0]) * rate <= budget).sum())
            raise WindowTooLong(max(fit, 1))  # the engine plans fewer moves at once
        if ticks > HARD_SAMPLE_LIMIT * budget:
            slow = int(np.argmax(scale))
            if scale[slow] > 10.0:  # after a seam the last window, planned again longer, may help
                raise (StuckSeam if frozen else FeedCollapse)(
                    f"the joint limits would need the feed cut to {100 / scale[slow]:.2g} % of programmed "
                    f"(a singularity or a move the machine cannot follow)", program.source, int(plan.lines[slow]))
            raise FircncError(f"a move lasting {plan.duration - plan.start[0]:.0f} s is too long to sample in one "
                              f"window (at most {HARD_SAMPLE_LIMIT * budget / rate:.0f} s at {rate:g} Hz: split it)",
                              program.source, int(plan.lines[-1]))


class StuckSeam(FircncError):
    """The window's motion cannot meet the tolerances and limits where it continues the last
    window's committed motion (its seam): a larger last window might have ended elsewhere."""


class FeedCollapse(FircncError):
    """The feed scaling slowed a move so far that the window's plan is too long to sample."""


class FeedUnanswered(FeedCollapse):
    """A move of an impatient window (:class:`_Window`) stayed over a limit while the exact-stop
    feed scaling slowed it :data:`UNANSWERED` times: the window is planned again with its pole
    turns at rest first, and only then slowed as far as the limits need."""


class FeedCrawl(FeedCollapse):
    """The exact-stop feed scaling slowed a move over :data:`CRAWL_SCALE` times near a waypoint
    that a try with more pole turns at rest turns on (``_Window.crawl_moves``), in a plan over
    :data:`CRAWL_TICKS` long: a feed cut that deep there is the slow-down a turn at rest avoids,
    and each step of it samples a plan that long (a random trunnion-ac program,
    tests/data/trunnion-ac-pole-run-turn.nc, crawled 60 s to a 772 s move). On the slow-down
    alone, at 100x 97 of 333 random programs planned longer cycles (up to 1.74x), 4 shorter."""


CRAWL_SCALE, CRAWL_REACH = 100.0, 2  # that slow-down, of a move within 2 moves of such a waypoint
CRAWL_TICKS = 100_000  # in a plan of over this many servo ticks


class RepairExhausted(FircncError):
    """The measured repair did not bring every sample within bounds in ``max_passes`` passes.
    ``stop_at_corners()``: the window's plan stopping at every new corner instead, where that
    keeps every bound, else None (see :func:`_plan_window`)."""

    stop_at_corners: Callable[[], "WindowPlan | None"] = staticmethod(lambda: None)


class WindowTooLong(Exception):
    """A window's plan lasts over ``PlanOptions.window_samples`` servo ticks before it is sampled:
    ``moves`` of its new moves (at least one) end within that many ticks of their first start."""

    def __init__(self, moves: int) -> None:
        super().__init__(f"window too long to sample; {moves} new moves fit")
        self.moves = moves


UNANSWERED, PLATEAU_FALL = 50.0, 0.01  # a move whose ratio fell under 1 % over a 50x slow-down
HARD_SAMPLE_LIMIT = 8  # window budgets a window that cannot be made smaller may last; beyond, it is refused


@dataclass(frozen=True)
class _Measured:
    """A plan, its samples and, per sample, the moves that may be under way ``[first, stop)``,
    the tool-tip error (mm), tool-axis error (rad) and the nearest move."""

    plan: Plan
    trajectory: Trajectory
    first: np.ndarray
    stop: np.ndarray
    tip_err: np.ndarray
    axis_err: np.ndarray
    nearest: np.ndarray


@dataclass(frozen=True)
class _ExactStop:
    """Where :func:`_exact_stop_scale` ended: feed ``scale`` (K) and ``window`` (own filter
    shares), each move's last measured ``ratio`` (K, 3), the joints where it starts and the
    joint polynomials q(s) of its moves (:mod:`fircnc.move_peaks`)."""

    scale: np.ndarray
    window: _Window
    ratio: np.ndarray
    start_joints: np.ndarray
    polynomials: JointPolynomials | None = None

    @property
    def move_time(self) -> np.ndarray:
        """(K) pulse plus filter delays of each move, s: its share of the exact-stop cycle."""
        pulse = self.window.pulses(self.scale)
        return pulse + self.window.total_delay(pulse)


def _own_filters(win: _Window, ratio: np.ndarray, pulse: np.ndarray, delays: np.ndarray,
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


def _leaves_reach(exc: UnreachableError, program: Program, line: int) -> FircncError:
    """The one-line error for a smoothed path that leaves the rotary axes' reach at ``line``."""
    return FircncError(f"the smoothed path leaves the reach of the rotary axes: {exc}", program.source, line)


def _closed_form_exact_stop(win: _Window, plan: Plan, poly: JointPolynomials) -> tuple[np.ndarray, np.ndarray] | None:
    """The first step of :func:`_exact_stop_scale` without sampling the whole exact-stop plan:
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
            raise _leaves_reach(exc, win.program, int(plan.lines[redo[exc.index]])) from None
    return ratio, start_joints


def _exact_stop_scale(win: _Window, scale: np.ndarray, start_joints: np.ndarray | None,
                      progress: Callable[[str, int, int], None] | None,
                      rest_moves: np.ndarray | None = None, resume: _ExactStop | None = None,
                      max_duration: float = np.inf) -> _ExactStop | None:
    """Feed scale per move (>= 1) at which each move, from rest to rest, meets the joint limits:
    Eqs. (14)-(15) iterated on the peaks of the exact-stop plan. The first step takes each
    move's peaks in closed form (:func:`_closed_form_exact_stop`), or samples the whole plan
    where a move comes near a singularity; later steps re-measure only the moves they changed
    (:func:`rest_to_rest_ratios`), then near a singularity the whole plan once more.
    Each move's scale is bracketed between the fastest known over its limits and the slowest
    known within them, so a step that overshot is bisected back.

    With ``resume`` (an earlier result: no first whole-plan measurement) the moves
    ``rest_moves`` (a mask: exact stops on both sides) take their own filters
    (:func:`_own_filters`, chosen again on each measurement for ``SHAPE_STEPS`` steps), scaled
    in time with their pulse; one that becomes slower than in ``resume`` goes back to that.
    """
    program, machine, fir, free_move = win.program, win.machine, win.fir, win.free_move
    rate, moves = win.options.servo_rate, program.move_count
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
            raise _leaves_reach(exc, program, int(program.move_lines[exc.index])) from None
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
            traj = win.run(plan, scale, near=start_joints)
            singular_since = False
            first, stop = active_range(plan, traj.t)
            ratio = move_limit_ratios(worst_limit_ratios(machine, traj.joints, rate), first, stop, moves)
            # each move's joints where it starts: later passes re-measure only the moves they slowed
            move_start_joints = traj.joints[np.minimum(np.searchsorted(traj.t, plan.start), len(traj.t) - 1)]
        else:
            ratio = ratio.copy()
            try:
                ratio[redo], near_singular = rest_to_rest_ratios(plan, redo, machine, rate, win.cone,
                                                                 move_start_joints[redo], steady)
                singular_since |= near_singular
            except UnreachableError as exc:
                raise _leaves_reach(exc, program, int(plan.lines[redo[exc.index]])) from None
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
        if win.crawl_moves is not None and resume is None and win.ticks(plan) > CRAWL_TICKS:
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
        # a move still over whose ratio did not fall with its last slow-down (a bridged free axis
        # that holds and ramps whatever the feed, say) takes twice that step (log scale) next
        measured = np.zeros(moves, dtype=bool)
        measured[redo] = True
        answered = (measured | full) & (last_step > 1.0) & ~feasible
        stalled = answered & (worst >= (1.0 - 1e-4) * last_worst)
        alpha = np.where(stalled & free_move, np.maximum(alpha, np.minimum(last_step**2, STALL_STEP)), alpha)
        # one whose ratio still falls less than its slow-down after WEAK_FROM steps (exponent e < 1/2
        # of the feed): the step that exponent asks for, (r / aim)^(1/e), at most STALL_STEP (a
        # move of a random mixed-bc program crept by 0.25 % a step and did not converge in 80)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            exponent = np.log(last_worst / worst) / np.log(last_step)
            weak = answered & ~stalled & (exponent < 0.5) & (step >= WEAK_FROM)
            step_asked = np.exp(np.log(worst / aim) / np.maximum(exponent, 1e-3))
        alpha = np.where(weak & free_move, np.maximum(alpha, np.minimum(step_asked, STALL_STEP)), alpha)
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
            feasible_at = np.where(feasible, feasible_at, np.inf)
        feasible_at = np.where(feasible, np.minimum(feasible_at, scale), feasible_at)
        # a feasible move this close to its limits is done: a faster try would gain little
        close = feasible & (ratio.max(axis=1) >= CLOSE_ENOUGH)
        over_at = np.where(feasible & ~close, over_at, np.maximum(over_at, scale))
        bracketed = np.isfinite(feasible_at) & (over_at > 0) & (over_at < feasible_at)
        wide = bracketed & (feasible_at > BRACKET_WIDTH * over_at)
        new = scale * alpha
        new = np.where(~feasible & np.isfinite(feasible_at), np.minimum(new, feasible_at), new)
        if step < BISECT_STEPS:
            new = np.where(wide, np.sqrt(feasible_at * over_at), np.where(bracketed, feasible_at, new))
        else:  # late steps only slow down, as the plain Eqs. (14)-(15) iteration: it always ends
            new = scale * alpha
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
            share[reshape], pulse_own = _own_filters(win, ratio, plan.pulse, now, np.where(reshape)[0])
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
        raise FircncError("feed scaling to the joint limits did not converge", program.source)
    return _ExactStop(scale, win, ratio, move_start_joints, poly)


def _with_own_filters(base: _ExactStop, moves: np.ndarray, start_joints: np.ndarray | None,
                      progress: Callable[[str, int, int], None] | None, max_duration: float = np.inf) -> _ExactStop:
    """``base`` with the moves of the mask ``moves`` (exact stops on both sides) on their own
    filters where that measures faster from rest to rest than ``base`` has them; the others kept.
    The scaling gives up (``base`` returned) where a step's plan lasts over ``max_duration`` s."""
    own = _exact_stop_scale(base.window, base.scale, start_joints, progress, moves, resume=base,
                            max_duration=max_duration)
    if own is None or own.window.filter_share is None:  # given up, or none took own filters
        return base
    slower = moves & (own.move_time >= base.move_time)
    if not slower.any():
        return own
    share = own.window.filter_share.copy()
    share[slower] = np.nan if base.window.filter_share is None else base.window.filter_share[slower]
    return _ExactStop(np.where(slower, base.scale, own.scale), replace(own.window, filter_share=share),
                      np.where(slower[:, None], base.ratio, own.ratio), base.start_joints, base.polynomials)


def plan_window(program: Program, machine: Machine, options: PlanOptions, fixed: FixedPrefix | None = None,
                progress: Callable[[str, int, int], None] | None = None,
                start_joints: np.ndarray | None = None, ends_program: bool = True,
                shrinkable: bool = False, lookahead: tuple[np.ndarray, np.ndarray] | None = None) -> WindowPlan:
    """Plan consecutive moves (a whole program, or one window of it after ``fixed``).

    The window ends at rest on its last waypoint (the program's end if ``ends_program``). Without ``fixed`` the joint solution starts
    nearest ``start_joints`` (mm, rad). ``lookahead``: the tool path after the window (tips and
    axes, (M, 3) each), for which its samples choose their solution too (see :class:`_Window`).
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
    see :class:`_Window`). Where the repair does not converge, :class:`RepairExhausted` carries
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
    win = _Window(program, machine, options, fir, way, base_pulse, fixed, free_move, cone,
                  min_delay=max(machine.controller.fir_min_delay, 2.0 / rate), shrinkable=shrinkable,
                  patient=patient, crawl_moves=crawl_moves, lookahead=lookahead)
    # a move with exact stops on both sides (G61, G9, zero tolerance; the program's start, and
    # its end where this window reaches it) runs on its own filters: nothing blends with it
    stop_before = np.concatenate([[fixed is None], (corner_pos <= 0) | (corner_ori <= 0)])
    stop_after = np.concatenate([(corner_pos <= 0) | (corner_ori <= 0), [ends_program]])
    rest_moves = stop_before & stop_after
    near = start_joints if history is None else history[-1]
    exact_stop = _exact_stop_scale(win, scale, near, progress)
    own_filters = options.own_filters and fir.order == 2  # own filters are chosen as two boxes
    if own_filters and (rest_moves & free_move).any():
        exact_stop = _with_own_filters(exact_stop, rest_moves & free_move, near, progress)
    win, scale = exact_stop.window, exact_stop.scale.copy()
    exact_stop_full = win.pulses(scale)
    exact_stop_pulse = exact_stop_full[free_move]
    exact_stop_scale = scale.copy()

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
    def finish(measured: _Measured, scale: np.ndarray) -> WindowPlan:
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
        over = move_limit_ratios(ratios * stuck[:, None, None], first, stop, moves)
        over[~free_move] = 0.0
        if slowed is not None:  # learn how each slowed move's ratios answered its feed cut
            learn = (slowed[1] > 1.0)[:, None] & (over > 0)
            repair_order = np.where(learn, observed_order(slowed[0], over, slowed[1], 0.5, repair_order),
                                    repair_order)
        alpha = np.maximum(feed_scale_step(over, repair_order, min_step=1.003), checked.tolerance_step)
        if checked.settled:
            break
        if fixed is not None and shrink[frozen - 1] == 0.0:
            _raise_at_a_stuck_seam(ratios, stop <= frozen, program, machine, int(program.move_lines[frozen]))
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
                stopped = _measured_exact_stop(run, exact_stop_scale, STOP_TRIES, scale, timed, np.inf)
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
        measured = checked.measured
        # never slower than the exact stop: where the repairs cost more than the blends gain,
        # stop at every new corner (the rest-to-rest feeds were measured feasible), if it measures so
        stopped_wins = [(win, exact_stop_scale, 1)]
        own_stop = free_move & ((np.arange(moves) < moves - 1) | ends_program)
        if own_filters and (own_stop & ~rest_moves).any():
            # and with every new move on its own filters, where their model says that may pay
            stopped = win.make_plan(exact_stop_full, np.where(free_corner, 0.0, timed), origin)
            share, widths = _own_filters(win, exact_stop.ratio, exact_stop_full, stopped.move_delays,
                                         np.where(own_stop)[0])
            estimate = stopped.duration - float((stopped.pulse + stopped.total_delay)[own_stop].sum()) \
                + float((widths * (1.0 + share.sum(axis=1))).sum())
            if estimate < OWN_STOP_MARGIN * measured.plan.duration:
                # a heavily slowed move's own filters can overshoot by far: give up beyond a few blends
                own = _with_own_filters(exact_stop, own_stop, near, progress,
                                        OWN_STOP_GIVE_UP * measured.plan.duration)
                stopped_wins.insert(0, (own.window, own.scale, STOP_TRIES))
        for stop_win, stop_scale, tries in stopped_wins:
            try:
                accepted = _measured_exact_stop(replace(run, win=stop_win), stop_scale, tries, scale, timed,
                                                measured.plan.duration)
            except WindowTooLong:  # over the sample budget, so slower than the blends measured within it
                accepted = None
            if accepted is not None:
                measured, scale = accepted
                break
    return finish(measured, scale)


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
    """A measured plan against the window's bounds: per-sample joint limit ratios ``ratios``
    (N, 3, n_joints), the overlap factor ``corner_shrink`` (K-1) of the corners blended at a
    sample out of tolerance, the feed step ``tolerance_step`` (K, >= 1) of the moves under way
    at one repaired by a lower feed instead (:func:`~fircnc.repair.tolerance_shrink`), the worst error over its
    tolerance ``tolerance_excess`` (> 1: out) and each move's worst velocity, acceleration and
    jerk ratios while under way ``over`` (K, 3)."""

    measured: _Measured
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
    start joints (see :meth:`_Window.measure`)."""

    win: _Window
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
        out[redo] = corner_overlaps(win.way, pulse, win.program.axis, self.corner_pos, self.corner_ori, win.options,
                                    win.fir, redo)
        return out

    def overlap(self, timed: np.ndarray, shrink: np.ndarray) -> np.ndarray:
        """(K-1) overlaps, s: the timed ones ``timed`` times the repair's factor ``shrink`` at
        the free corners; committed corners keep theirs."""
        return np.where(self.free_corner, timed * shrink, timed)

    def measure(self, pulse: np.ndarray, overlap: np.ndarray, scale: np.ndarray,
                last: _Measured | None = None) -> _Measured:
        """The plan of pulses ``pulse`` (s) and overlaps ``overlap`` (s) at feed scale ``scale``,
        sampled and measured; where it changes few moves from ``last``, only around them
        (:func:`_few_changes`)."""
        win = self.win
        previous = last if last is not None and _few_changes(last.plan, pulse, overlap,
                                                             win.options.servo_rate) else None
        plan = win.make_plan(pulse, overlap, self.origin, None if previous is None else previous.plan)
        return win.measure(plan, scale, self.first_tick, self.history, self.start_joints, previous)

    def check(self, measured: _Measured, sharpest_only: bool = False, feed_allowed: bool = True) -> _Checked:
        """``measured`` against the tolerances and the joint limits; ``sharpest_only``: a sample
        out of the position tolerance shrinks only the sharpest corners near it; not
        ``feed_allowed``: none is repaired by a lower feed (see :func:`~fircnc.repair.tolerance_shrink`)."""
        moves = self.win.program.move_count
        ratios = limit_ratio_series(self.win.machine, measured.trajectory.joints, self.win.options.servo_rate)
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
                         duration: float) -> tuple[_Measured, np.ndarray] | None:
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
    gap may have grown by, see :meth:`_Window.make_plan`) to re-measure only around them."""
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
                          "(fircnc unwinds it only at a rapid between cuts, turning in place where the tool "
                          "axis is clear of the singularity; a program in rotary angles follows its own "
                          "unwinds)" if wound else ""),
                      program.source, int(plan.lines[move]))


def _range_shrink(machine: Machine, measured: _Measured, overlap: np.ndarray) -> tuple[float, np.ndarray]:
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
