"""One call from files to a planned, sampled trajectory: what the CLI and the library share."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from typing import Iterable, Iterator

from fircnc.engine import Block, PlanResult, collect, prepare_pieces, prepare_program, stream_plan
from fircnc.gcode import Program, iter_program, parse_program, program_slice
from fircnc.machine import Machine, load_machine
from fircnc.measure import QUANTITIES, LimitPeak, limit_peaks
from fircnc.report import ProgramReport, ReportBuilder
from fircnc.errors import FircncError
from fircnc.planner import PlanOptions, matched_fir_delays, plan_window
from fircnc.unwind import unwound
from fircnc.wording import count, counted


def _span(low: float, high: float) -> str:
    return f"{low:g}" if low == high else f"{low:g}-{high:g}"


class StreamSummary:
    """Running totals of a planned program, fed one :class:`~fircnc.engine.Block` at a time:
    what ``fircnc interpolate`` prints, and the measured :class:`~fircnc.report.ProgramReport`
    of ``fircnc report`` (a :class:`~fircnc.report.ReportBuilder` fed the same blocks: joint
    peaks are finite differences across block seams)."""

    def __init__(self, machine: Machine, options: PlanOptions, source: str) -> None:
        self.machine, self.options, self.source = machine, options, source
        self.moves = self.blended = self.corners = self.scaled = self.fed = self.pole_turns = 0
        self.timed = self.timed_scaled = 0  # inverse-time (G93) moves, and those slowed
        self.start_turn = 0.0  # s at rest turning from the programmed start angles
        self.exact_stop_duration = self.duration = 0.0
        self.max_scale = 1.0
        self.passes = self.windows = self.widest = 0
        self.counts: dict[str, int] = {}
        self.measured = ReportBuilder(machine, source, options.servo_rate)
        self._tolerance = np.zeros(2)  # the loosest position (mm) and orientation (rad) tolerance
        self._tightest = np.full(2, np.inf)  # and the tightest
        self._feed = -np.inf  # the highest programmed feed, mm/s

    def add(self, block: Block) -> None:
        self.moves += len(block.pulse)
        self.blended += int((block.overlap > 0).sum())
        self.corners += len(block.overlap)
        self.pole_turns += block.pole_turns
        self.start_turn += block.start_turn
        # rapids (G0) have no programmed feed to fall short of; inverse-time moves (G93) a time
        fed, timed = ~np.isnan(block.programmed_feed), block.inverse_time
        slowed = block.feed_scale > 1.0 + 1e-9
        self.fed += int(fed.sum())
        self.scaled += int((slowed & fed).sum())
        self.timed += int(timed.sum())
        self.timed_scaled += int((slowed & timed).sum())
        self.max_scale = max(self.max_scale, float(np.max(block.feed_scale[fed | timed], initial=1.0)))
        if len(block.feed_scale):
            self.duration = max(self.duration, float(block.end.max()))
        self.exact_stop_duration += block.exact_stop_time
        self.passes = max(self.passes, block.passes)
        self.windows += 1
        self.widest = max(self.widest, len(block.pulse))
        self.measured.add(block.t, block.joints, block.tip, block.tip_error, block.axis_error, block.line)
        self.measured.add_corners(block.corner_distance, block.corner_angle)
        self._tolerance = np.maximum(self._tolerance, [np.max(block.position_tolerance, initial=0.0),
                                                       np.max(block.orientation_tolerance, initial=0.0)])
        self._tightest = np.minimum(self._tightest, [np.min(block.position_tolerance, initial=np.inf),
                                                     np.min(block.orientation_tolerance, initial=np.inf)])
        self._feed = float(np.fmax.reduce(block.programmed_feed, initial=self._feed))

    @property
    def samples(self) -> int:
        return self.measured.samples

    @property
    def tip_error(self) -> float:
        """The worst measured tool-tip deviation so far, mm."""
        return max(self.measured.tip[0], 0.0)

    @property
    def axis_error(self) -> float:
        """The worst measured tool-axis deviation so far, rad."""
        return max(self.measured.axis[0], 0.0)

    def report(self) -> ProgramReport:
        """The measured report of everything fed so far (see :mod:`fircnc.report`)."""
        feed = self._feed if np.isfinite(self._feed) else float("nan")
        return self.measured.finish(float(self._tolerance[0]), float(self._tolerance[1]), feed, self.blended,
                                    self.corners)

    @property
    def worst(self) -> tuple[float, int, int, float]:
        """The worst joint limit ratio measured so far: ratio, joint, quantity, value (internal units)."""
        peaks = self.measured.joint_peaks
        j, q = np.unravel_index(int(np.argmax(peaks.ratio)), peaks.ratio.shape)
        ratio = max(float(peaks.ratio[j, q]), 0.0)
        return ratio, int(j), int(q), ratio * float(peaks.limits[j, q])

    def add_counts(self, counts: dict[str, int]) -> None:
        for key, value in counts.items():
            self.counts[key] = self.counts.get(key, 0) + value

    def _program_tolerances(self) -> str:
        """Where the program set its own tolerances (G64 P Q): the range in effect."""
        o = self.options
        command_line = [o.position_tolerance, o.orientation_tolerance]
        if not np.isfinite(self._tightest).all() or (np.allclose(self._tightest, command_line)
                                                     and np.allclose(self._tolerance, self._tightest)):
            return ""
        (p0, a0), (p1, a1) = self._tightest, self._tolerance
        return f" (in the program's blocks: {_span(p0, p1)} mm / {_span(a0, a1)} rad)"

    def lines(self) -> list[str]:
        """A short human summary: moves, cycle time, feeds scaled, worst errors and ratios."""
        o = self.options
        ratio, j, q, value = self.worst
        joint = self.machine.joints[j]
        quantity = QUANTITIES[q]
        unit = {"velocity": "/s", "acceleration": "/s^2", "jerk": "/s^3"}[quantity]
        delays = " + ".join(f"{d * 1e3:g}" for d in o.fir_delays)
        rapid = o.rapid_filters()
        if rapid is not None:
            delays += " (rapids " + " + ".join(f"{d * 1e3:.3g}" for d in rapid) + ")"
        out = [
            f"program   {self.source}: {count(self.moves, 'move')}, {count(self.blended, 'corner')} blended, "
            f"{count(self.corners - self.blended, 'exact stop')}"
            + (f" ({self.pole_turns} to turn the free rotary axis at rest on a pole)" if self.pole_turns else ""),
            f"machine   {self.machine.name}, FIR {delays} ms, {o.tolerance_mode} tolerance "
            f"{o.position_tolerance:g} mm / {o.orientation_tolerance:g} rad" + self._program_tolerances(),
            f"cycle     {self.duration:.4f} s (exact stop {self.exact_stop_duration:.4f} s), "
            f"{self.samples} samples at {o.servo_rate:g} Hz"
            + (f", the first {self.start_turn:.3f} s turning the free rotary axis at rest from the programmed "
               f"start angles" if self.start_turn else ""),
            (f"feed      {self.scaled} of {self.fed} moves at a programmed feed (G94 F)"
             + (f" and {self.timed_scaled} of {self.timed} in inverse time (G93)" if self.timed else "")
             + f" slowed for the joint limits or the tolerances (lowest {100.0 / self.max_scale:.1f} % of programmed)")
            if self.fed or self.timed else "feed      no moves at a programmed feed: rapids (G0) only",
            f"errors    tool tip {self.tip_error:.4f} mm, tool axis {self.axis_error:.5f} rad (measured)",
            f"limits    worst {joint.name} {quantity} {value * joint.user_scale:.6g} {joint.unit}{unit} "
            f"= {100 * ratio:.2f} % of limit",
            f"planning  {count(self.windows, 'window')} of at most {count(self.widest, 'move')} (--window {o.window}"
            f"{'; longer where a seam would fall near a singularity' if self.widest > o.window else ''}), "
            f"at most {count(self.passes, 'pass', 'passes')} each",
        ]
        for key, value in sorted(self.counts.items()):
            if key != "blocks with motion":
                kind = "ignored" if any(w in key for w in ("ignored", "dropped", "skipped")) else "read"
                out.append(f"{kind:<9} {counted(value, key)}")
        return out


@dataclass(frozen=True)
class Interpolation:
    """The result of interpolating one program on one machine, in memory: ``program`` as
    written, ``result`` planned on it as prepared (:func:`~fircnc.engine.prepare_program`:
    collinear runs merged, long moves split)."""

    machine: Machine
    program: Program
    options: PlanOptions
    result: PlanResult
    summary: StreamSummary

    @property
    def trajectory(self):
        return self.result.trajectory

    def peaks(self) -> list[LimitPeak]:
        return limit_peaks(self.machine, self.trajectory.joints, self.options.servo_rate)

    def summary_lines(self) -> list[str]:
        return self.summary.lines()


FIR_TRIAL_MOVES = 1000  # moves of the program's start planned with each candidate for fir: auto


def fir_candidates(program: Program, machine: Machine) -> list[tuple[float, float]]:
    """Delay pairs tried by ``fir: auto``: the machine's own, and the matched delays
    (:func:`~fircnc.planner.matched_fir_delays`) stretched where 5-axis joint motion needs it;
    none below the machine's ``fir_min_delay``."""
    t1, t2 = matched_fir_delays(program, machine, machine.controller.fir_min_delay)
    own = machine.controller.fir_delays
    pairs = [own] if len(own) == 2 else []
    pairs += [(t1, t2), (1.5 * t1, 1.5 * t2), (2 * t1, 2 * t2), (2 * t1, t2), (t1, 2 * t2), (3 * t1, 1.5 * t2)]
    floor = machine.controller.fir_min_delay
    return [tuple(sorted(p, reverse=True)) for p in pairs if min(p) >= floor - 1e-12]


REFINE_STEP = 0.9  # fir: auto then shortens one delay at a time by this factor ...
REFINE_TRIALS = 4  # ... in up to this many more trials, while that finishes sooner


def choose_fir(program: Program, machine: Machine, options: dict) -> tuple[float, ...]:
    """``fir: auto``: of :func:`fir_candidates`, the delays that finish the program's first
    ``FIR_TRIAL_MOVES`` moves as planned (:func:`~fircnc.engine.prepare_program`: collinear runs
    merged) soonest within the tolerances and limits (each fully planned), then shortened one
    delay at a time (by ``REFINE_STEP``, none below the machine's ``fir_min_delay``) while the
    trial finishes sooner."""
    prepared = prepare_program(program, machine, PlanOptions.for_machine(machine, **{**options, "fir_delays": None}))
    trial = program_slice(prepared, 0, min(prepared.move_count, FIR_TRIAL_MOVES))
    floor = machine.controller.fir_min_delay
    tried: dict[tuple[float, ...], float] = {}

    def duration(delays: tuple[float, ...]) -> float:
        if delays not in tried:
            opts = PlanOptions.for_machine(machine, **{**options, "fir_delays": delays})
            try:
                tried[delays] = plan_window(trial, machine, opts).plan.duration
            except FircncError:
                tried[delays] = np.inf
        return tried[delays]

    best = min(fir_candidates(program, machine), key=duration, default=None)
    if best is None or not np.isfinite(duration(best)):
        return machine.controller.fir_delays
    trials, which = 0, 0
    while trials < REFINE_TRIALS and which < len(best):
        shorter = list(best)
        shorter[which] *= REFINE_STEP
        candidate = tuple(sorted(shorter, reverse=True))
        if shorter[which] < floor - 1e-12 or candidate in tried:
            which += 1
            continue
        trials += 1
        if duration(candidate) < duration(best):
            best = candidate  # and shorten the same delay again
        else:
            which += 1
    return best


def _with_fir(machine: Machine, program: Program, options: dict) -> dict:
    """``options`` with ``fir_delays`` resolved: ``"auto"`` (or the machine's ``fir: auto`` when
    none is given) becomes the delays of :func:`choose_fir`."""
    wanted = options.get("fir_delays")
    if wanted == "auto" or (wanted is None and machine.controller.fir_auto):
        return {**options, "fir_delays": choose_fir(program, machine, {**options, "fir_delays": None})}
    return options


def _summarised(blocks: Iterable[Block], summary: StreamSummary) -> Iterator[Block]:
    for block in blocks:
        summary.add(block)
        yield block


def interpolate(program_path: str | Path, machine: str | Path | Machine | None = None, progress=None,
                **options) -> Interpolation:
    """Parse, plan and sample a whole program in memory. ``options`` override :class:`PlanOptions`
    fields; ``progress`` is passed to :func:`~fircnc.engine.stream_plan`."""
    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    program = parse_program(program_path, mach)
    opts = PlanOptions.for_machine(mach, **_with_fir(mach, program, options))
    summary = StreamSummary(mach, opts, program.source)
    prepared = prepare_program(program, mach, opts)
    summary.add_counts(prepared.counts)
    blocks = _summarised(stream_plan([prepared], mach, opts, progress), summary)
    return Interpolation(mach, program, opts, collect(blocks, prepared, mach, opts), summary)


@dataclass(frozen=True)
class Stream:
    """A program planned as it is read: iterate for :class:`~fircnc.engine.Block` s, one per
    window; ``summary`` is complete once the iteration is. Memory is bounded by the window."""

    machine: Machine
    options: PlanOptions
    summary: StreamSummary
    blocks: Iterator[Block]

    def __iter__(self) -> Iterator[Block]:
        return self.blocks


def stream(program_path: str | Path, machine: str | Path | Machine | None = None, progress=None,
           **options) -> Stream:
    """Plan a program window by window while reading it: ``for block in fircnc.stream(path): ...``.

    ``options`` override :class:`PlanOptions` fields (e.g. ``window``, ``position_tolerance``).
    """
    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    reader = iter_program(program_path, mach)
    first = next(reader)  # read now: bad input fails here, and fir: auto looks at its feeds
    opts = PlanOptions.for_machine(mach, **_with_fir(mach, first, options))
    summary = StreamSummary(mach, opts, str(program_path))

    def pieces() -> Iterator[Program]:
        for piece in prepare_pieces(itertools.chain([first], reader), mach, opts):
            summary.add_counts(piece.counts)
            yield piece

    return Stream(mach, opts, summary, _summarised(stream_plan(pieces(), mach, opts, progress), summary))


def report_for(interp: Interpolation) -> ProgramReport:
    """Measure an interpolation's own output (see :mod:`fircnc.report`): its summary's report."""
    return interp.summary.report()


def report_stream(program_path: str | Path, machine: str | Path | Machine | None = None, progress=None,
                  **options) -> ProgramReport:
    """Plan a program window by window (:func:`stream`) and measure each block as it comes:
    the report of :func:`report_for` in memory bounded by the window."""
    planned = stream(program_path, machine, progress, **options)
    for _ in planned:
        pass
    return planned.summary.report()


LOG_LEAST_SAMPLES = 4  # a jerk is a third difference


def _check_log(t: np.ndarray, joints: np.ndarray, machine: Machine, where: str, mcap: bool) -> None:
    """Refuse a log that cannot be measured: times and joints not numbers, times that do not
    increase, fewer than :data:`LOG_LEAST_SAMPLES` samples; named by the CSV line (after the
    header) or, in an MCAP log, by the sample."""
    def fail(message: str, row: int | None) -> FircncError:
        if row is None or not mcap:
            return FircncError(message, where, None if row is None else row + 2)
        return FircncError(f"sample {row + 1}: {message}", where)

    table = np.column_stack([t, joints])
    bad = ~np.isfinite(table)
    if bad.any():
        row, column = (int(i) for i in np.argwhere(bad)[0])
        name = (["t"] + [j.name for j in machine.joints])[column]
        raise fail(f"{name} is {table[row, column]}: the log's times and joints must be numbers", row)
    if len(t) < LOG_LEAST_SAMPLES:
        raise fail(f"the log has {len(t)} samples: at least {LOG_LEAST_SAMPLES} are needed to measure the jerk",
                   None)
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        row = int(back[0]) + 1
        raise fail(f"t = {t[row]:g} s is not after the sample before (t = {t[row - 1]:g} s): the log's times "
                   f"must increase", row)


def report_log(program_path: str | Path, log_path: str | Path, machine: str | Path | Machine | None = None,
               position_tolerance: float | None = None, orientation_tolerance: float | None = None):
    """Measure a joint log in fircnc's MCAP (``.mcap``) or CSV format (any other name; whoever
    wrote it) against a program and machine."""
    from fircnc.errors import FircncError
    from fircnc.report import measure
    from fircnc.writers.csv import LogRowError, csv_header, read_csv
    from fircnc.writers.mcap import read_mcap_joints

    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    program = unwound(parse_program(program_path, mach), mach)  # as the planner runs its rapids
    suffix = Path(log_path).suffix.lower()
    if suffix == ".rrd":
        raise FircncError("a Rerun recording is not read as a log: give fircnc's CSV or MCAP", str(log_path))
    if suffix == ".mcap":
        try:
            t, joints = read_mcap_joints(log_path, mach)
        except Exception as exc:  # the mcap library raises assorted errors (struct, its own) on a file
            # that is not MCAP or is cut short: each is a log that cannot be read
            raise FircncError(f"cannot read the log: {exc or type(exc).__name__}", str(log_path)) from None
    else:
        try:
            header, data = read_csv(log_path)
        except UnicodeDecodeError:
            raise FircncError("cannot read the log: not a CSV text file", str(log_path)) from None
        except LogRowError as exc:
            raise FircncError(str(exc), str(log_path), exc.line) from None
        except (OSError, ValueError) as exc:
            raise FircncError(f"cannot read the log: {exc}", str(log_path)) from None
        t = data[:, 0]
        want = csv_header(mach)[:1 + len(mach.joints)]
        if header[:len(want)] != want:
            raise FircncError(f"the log's columns {','.join(header[:len(want)])} are not {','.join(want)}",
                              str(log_path), 1)
        joints = data[:, 1:1 + len(mach.joints)] / mach.user_scale
    _check_log(t, joints, mach, str(log_path), suffix == ".mcap")
    c = mach.controller
    pos = c.position_tolerance if position_tolerance is None else position_tolerance
    ori = c.orientation_tolerance if orientation_tolerance is None else orientation_tolerance
    tol_p = np.where(np.isnan(program.position_tolerance), pos, program.position_tolerance)
    tol_o = np.where(np.isnan(program.orientation_tolerance), ori, program.orientation_tolerance)
    return measure(mach, program, t, joints, float(tol_p.max()), float(tol_o.max()))
