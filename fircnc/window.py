"""One planning window and what its steps share: the committed prefix it continues
(:class:`FixedPrefix`), its waypoints and pulses, how a plan of it is made, sampled with inverse
kinematics and measured (:class:`Window`), and the errors by which a window's planning gives up.
Units: mm, s, rad. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

from fircnc.errors import FircncError
from fircnc.fir import FirChain
from fircnc.gcode import Program
from fircnc.kinematics import UnreachableError, jump_from_history
from fircnc.machine import Machine
from fircnc.measure import path_errors
from fircnc.trajectory import Plan, Trajectory, active_range, layout, resample, sample, sample_times

if TYPE_CHECKING:
    from fircnc.planner import PlanOptions, WindowPlan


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
class Window:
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

    def rapid_fir(self) -> FirChain | None:
        """The filters of the window's rapids that blend (:meth:`~fircnc.planner.PlanOptions.rapid_filters`),
        None where it has none or they run on the chain."""
        delays = self.options.rapid_filters()
        return None if delays is None or not self.rapid_moves().any() else FirChain(delays)

    def rapid_moves(self) -> np.ndarray:
        """(K) mask of the window's new rapids (committed ones keep their filters)."""
        rapid = np.asarray(self.program.rapid, dtype=bool).copy()
        if self.fixed is not None:
            rapid[:len(self.fixed.pulse)] = False
        return rapid

    def delays(self, pulse: np.ndarray) -> np.ndarray | None:
        """(K, n) filter delays (s) of each move at pulses ``pulse`` (s); None: the chain's for all.
        Rapids run on the rapids' filters (:meth:`rapid_fir`) unless they take their own."""
        committed = None if self.fixed is None else self.fixed.delays
        rapid_delays = self.options.rapid_filters()
        rapid = None if rapid_delays is None else self.rapid_moves()
        if rapid is not None and not rapid.any():
            rapid = None
        if self.filter_share is None and committed is None and rapid is None:
            return None
        out = np.tile(np.array(self.fir.delays), (len(pulse), 1))
        if rapid is not None:
            out[rapid] = rapid_delays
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
                previous: "Measured | None" = None) -> "Measured":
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
            return Measured(plan, traj, first, stop, tip_err, axis_err, nearest)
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
        return Measured(plan, traj, first, stop, tip_err, axis_err, nearest)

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
            raise leaves_reach(exc, program, line) from None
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
    """A move of an impatient window (:class:`Window`) stayed over a limit while the exact-stop
    feed scaling slowed it :data:`UNANSWERED` times: the window is planned again with its pole
    turns at rest first, and only then slowed as far as the limits need."""


class FeedCrawl(FeedCollapse):
    """The exact-stop feed scaling slowed a move over :data:`CRAWL_SCALE` times near a waypoint
    that a try with more pole turns at rest turns on (``Window.crawl_moves``), in a plan over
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
class Measured:
    """A plan, its samples and, per sample, the moves that may be under way ``[first, stop)``,
    the tool-tip error (mm), tool-axis error (rad) and the nearest move."""

    plan: Plan
    trajectory: Trajectory
    first: np.ndarray
    stop: np.ndarray
    tip_err: np.ndarray
    axis_err: np.ndarray
    nearest: np.ndarray


def leaves_reach(exc: UnreachableError, program: Program, line: int) -> FircncError:
    """The one-line error for a smoothed path that leaves the rotary axes' reach at ``line``."""
    return FircncError(f"the smoothed path leaves the reach of the rotary axes: {exc}", program.source, line)
