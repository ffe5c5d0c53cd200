"""One call from files to a planned, sampled trajectory: what the CLI and the library share."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fircnc.gcode import Program, parse_program
from fircnc.machine import Machine, load_machine
from fircnc.measure import LimitPeak, limit_peaks
from fircnc.engine import PlanResult, plan_program
from fircnc.planner import PlanOptions


@dataclass(frozen=True)
class Interpolation:
    """The result of interpolating one program on one machine."""

    machine: Machine
    program: Program
    options: PlanOptions
    result: PlanResult

    @property
    def trajectory(self):
        return self.result.trajectory

    def peaks(self) -> list[LimitPeak]:
        return limit_peaks(self.machine, self.trajectory.joints, self.options.servo_rate)

    def summary_lines(self) -> list[str]:
        """A short human summary: moves, cycle time, feeds scaled, worst errors and ratios."""
        r, p = self.result, self.program
        plan = r.plan
        scaled = int((r.feed_scale > 1.0 + 1e-9).sum())
        worst = max(self.peaks(), key=lambda pk: pk.ratio)
        joint = self.machine.joints[self.machine.index(worst.joint)]
        unit = {"velocity": "/s", "acceleration": "/s^2", "jerk": "/s^3"}[worst.quantity]
        blended = int((plan.overlap > 0).sum())
        lines = [
            f"program   {p.source}: {p.move_count} moves, {blended} corners blended, "
            f"{len(plan.overlap) - blended} exact stops",
            f"machine   {self.machine.name}, FIR {' + '.join(f'{d * 1e3:g}' for d in plan.fir.delays)} ms, "
            f"{self.options.tolerance_mode} tolerance {self.options.position_tolerance:g} mm / "
            f"{self.options.orientation_tolerance:g} rad",
            f"cycle     {plan.duration:.4f} s (exact stop {r.exact_stop_duration:.4f} s), "
            f"{len(self.trajectory.t)} samples at {self.options.servo_rate:g} Hz",
            f"feed      {scaled} of {p.move_count} moves slowed to the joint limits "
            f"(lowest {100.0 / r.feed_scale.max():.1f} % of programmed)",
            f"errors    tool tip {r.tip_error.max():.4f} mm, tool axis {r.axis_error.max():.5f} rad (measured)",
            f"limits    worst {worst.joint} {worst.quantity} "
            f"{worst.value * joint.user_scale:.6g} {joint.unit}{unit} = {100 * worst.ratio:.2f} % of limit",
        ]
        for key, value in sorted(p.counts.items()):
            if key != "blocks with motion":
                lines.append(f"ignored   {value} {key}")
        return lines


def interpolate(program_path: str | Path, machine: str | Path | Machine | None = None, progress=None,
                **options) -> Interpolation:
    """Parse, plan and sample a program. ``options`` override :class:`PlanOptions` fields;
    ``progress`` is passed to :func:`~fircnc.planner.plan_program`."""
    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    program = parse_program(program_path, mach)
    opts = PlanOptions.for_machine(mach, **options)
    return Interpolation(mach, program, opts, plan_program(program, mach, opts, progress))


def corner_errors(interp: Interpolation) -> tuple[np.ndarray, np.ndarray]:
    """The paper's corner errors at every blend midpoint: distance (mm) and angle (rad), Eqs. (10)-(11)."""
    from fircnc.measure import angle_between
    from fircnc.trajectory import poses

    plan = interp.result.plan
    tip, axis = poses(plan, plan.blend_midpoints())
    corner = interp.program
    return (np.linalg.norm(tip - corner.tip[1:-1], axis=1), angle_between(axis, corner.axis[1:-1]))


def report_for(interp: Interpolation):
    """Measure an interpolation's own output (see :mod:`fircnc.report`)."""
    from fircnc.measure import path_errors
    from fircnc.report import measure
    from fircnc.trajectory import active_range

    r = interp.result
    traj = r.trajectory
    first, stop = active_range(r.plan, traj.t)
    tip_err, axis_err, seg = path_errors(traj.tip, traj.axis, interp.program.tip, interp.program.axis, first, stop)
    dist, angle = corner_errors(interp)
    return measure(interp.machine, interp.program, traj.t, traj.joints,
                   float(np.max(r.position_tolerance)), float(np.max(r.orientation_tolerance)),
                   tip_err, axis_err, seg,
                   (float(dist.max()) if len(dist) else 0.0, float(angle.max()) if len(angle) else 0.0),
                   blended=int((r.plan.overlap > 0).sum()))


def report_log(program_path: str | Path, log_path: str | Path, machine: str | Path | Machine | None = None,
               position_tolerance: float | None = None, orientation_tolerance: float | None = None):
    """Measure a joint log in fircnc's CSV format (whoever wrote it) against a program and machine."""
    from fircnc.errors import FircncError
    from fircnc.report import measure
    from fircnc.writers.csv import csv_header, read_csv

    mach = machine if isinstance(machine, Machine) else load_machine(machine)
    program = parse_program(program_path, mach)
    try:
        header, data = read_csv(log_path)
    except (OSError, ValueError) as exc:
        raise FircncError(f"cannot read the log: {exc}", str(log_path)) from None
    want = csv_header(mach)[:1 + len(mach.joints)]
    if header[:len(want)] != want:
        raise FircncError(f"the log's columns {','.join(header[:len(want)])} are not {','.join(want)}", str(log_path), 1)
    joints = data[:, 1:1 + len(mach.joints)] / mach.user_scale
    c = mach.controller
    pos = c.position_tolerance if position_tolerance is None else position_tolerance
    ori = c.orientation_tolerance if orientation_tolerance is None else orientation_tolerance
    tol_p = np.where(np.isnan(program.position_tolerance), pos, program.position_tolerance)
    tol_o = np.where(np.isnan(program.orientation_tolerance), ori, program.orientation_tolerance)
    return measure(mach, program, data[:, 0], joints, float(tol_p.max()), float(tol_o.max()))
