"""Measurements of a joint trajectory against its program and machine: the ``fircnc report`` core.

Everything is measured on the servo samples (not estimated from formulas): tool-tip deviation
from the programmed polyline, tool-axis deviation from the programmed axis interpolated along
the move, the paper's corner errors, per-joint peak velocity / acceleration / jerk (finite
differences) with their ratio to the limit, range use, feeds. Units: mm, s, deg, rad. No I/O.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from fircnc.gcode import Program
from fircnc.kinematics import forward_kinematics
from fircnc.machine import Machine
from fircnc.measure import QUANTITIES, angle_between, limit_peaks, segment_projection

UNIT_SUFFIX = {"velocity": "/s", "acceleration": "/s^2", "jerk": "/s^3"}


@dataclass(frozen=True)
class JointReport:
    """Peaks of one joint in user units (mm or deg per s^k) with ratio to limit, time and line."""

    joint: str
    unit: str
    peaks: dict
    range_used: tuple[float, float]
    range_limit: tuple[float | None, float | None]


@dataclass(frozen=True)
class ProgramReport:
    """What ``fircnc report`` says about one program (keys are stable: see README)."""

    program: str
    machine: str
    samples: int
    cycle_time: float
    tip_deviation: float
    tip_deviation_line: int
    axis_deviation: float
    axis_deviation_line: int
    corner_distance: float
    corner_angle: float
    position_tolerance: float
    orientation_tolerance: float
    feed_mean: float
    feed_min: float
    feed_programmed: float
    blended_corners: int
    exact_stops: int
    joints: list[JointReport] = field(default_factory=list)
    violations: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.violations

    def to_dict(self) -> dict:
        return asdict(self) | {"ok": self.ok}


def nearest_on_path(tip: np.ndarray, axis: np.ndarray, program: Program, chunk: int = 4096
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tool-tip deviation (mm), tool-axis deviation (rad) and move index for every sample,
    searching every move of the program (a log carries no timing to narrow the search)."""
    way_tip, way_axis = program.tip, program.axis
    a, b = way_tip[:-1], way_tip[1:]
    n, m = len(tip), len(a)
    dist = np.empty(n)
    ang = np.empty(n)
    seg = np.empty(n, dtype=int)
    per = max(1, chunk * 64 // max(m, 1))
    for lo in range(0, n, per):
        p = tip[lo:lo + per]
        rows = len(p)
        pr = np.repeat(p, m, axis=0)
        s, d = segment_projection(pr, np.tile(a, (rows, 1)), np.tile(b, (rows, 1)))
        d = d.reshape(rows, m)
        best = np.argmin(d, axis=1)
        s = s.reshape(rows, m)[np.arange(rows), best]
        prog = (1 - s)[:, None] * way_axis[best] + s[:, None] * way_axis[best + 1]
        dist[lo:lo + rows] = d[np.arange(rows), best]
        ang[lo:lo + rows] = angle_between(axis[lo:lo + per], prog)
        seg[lo:lo + rows] = best
    return dist, ang, seg


def measure(machine: Machine, program: Program, t: np.ndarray, joints: np.ndarray,
            position_tolerance: float, orientation_tolerance: float,
            tip_error: np.ndarray | None = None, axis_error: np.ndarray | None = None,
            segment: np.ndarray | None = None, corner_errors: tuple[float, float] = (np.nan, np.nan),
            blended: int | None = None) -> ProgramReport:
    """Report on a trajectory: ``t`` (N) s and ``joints`` (N,5) in internal units (mm, rad).

    Path errors are measured here unless the caller passes them (the planner's own, which
    searches the moves under way at each sample).
    """
    tip, axis = forward_kinematics(machine, joints)
    if tip_error is None or axis_error is None or segment is None:
        tip_error, axis_error, segment = nearest_on_path(tip, axis, program)
    rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    lines = program.move_lines
    violations: list[str] = []
    i_tip, i_axis = int(np.argmax(tip_error)), int(np.argmax(axis_error))
    if tip_error[i_tip] > position_tolerance + 1e-9:
        violations.append(f"line {lines[segment[i_tip]]}: tool tip {tip_error[i_tip]:.4f} mm from the path "
                          f"(tolerance {position_tolerance:g} mm) at t = {t[i_tip]:.3f} s")
    if axis_error[i_axis] > orientation_tolerance + 1e-9:
        violations.append(f"line {lines[segment[i_axis]]}: tool axis {axis_error[i_axis]:.5f} rad off "
                          f"(tolerance {orientation_tolerance:g} rad) at t = {t[i_axis]:.3f} s")
    joint_reports = []
    low, high = machine.ranges()
    peaks = limit_peaks(machine, joints, rate)
    for j, joint in enumerate(machine.joints):
        scale = joint.user_scale
        mine = {pk.quantity: pk for pk in peaks if pk.joint == joint.name}
        table = {}
        for quantity in QUANTITIES:
            pk = mine[quantity]
            idx = min(pk.index, len(t) - 1)
            line = int(lines[segment[idx]])
            table[quantity] = {"peak": pk.value * scale, "ratio": pk.ratio, "t": float(t[idx]), "line": line}
            if pk.ratio > 1.0 + 1e-9:
                violations.append(f"line {line}: joint {joint.name} {quantity} {pk.value * scale:.6g} "
                                  f"{joint.unit}{UNIT_SUFFIX[quantity]} is {100 * pk.ratio:.1f} % of its limit "
                                  f"at t = {t[idx]:.3f} s")
        used = (float(joints[:, j].min() * scale), float(joints[:, j].max() * scale))
        limit = (None if not np.isfinite(low[j]) else float(low[j] * scale),
                 None if not np.isfinite(high[j]) else float(high[j] * scale))
        if (limit[0] is not None and used[0] < limit[0] - 1e-9) or (limit[1] is not None and used[1] > limit[1] + 1e-9):
            violations.append(f"joint {joint.name} leaves its range {limit[0]:g}..{limit[1]:g} {joint.unit}")
        joint_reports.append(JointReport(joint.name, joint.unit, table, used, limit))
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) * rate
    moving = speed > 1e-6
    programmed = program.feed[np.isfinite(program.feed)]
    if blended is None:
        blended = int((~program.exact_stop[:-1]).sum())
    return ProgramReport(
        program=program.source, machine=machine.name, samples=len(t), cycle_time=float(t[-1] - t[0]),
        tip_deviation=float(tip_error[i_tip]), tip_deviation_line=int(lines[segment[i_tip]]),
        axis_deviation=float(axis_error[i_axis]), axis_deviation_line=int(lines[segment[i_axis]]),
        corner_distance=float(corner_errors[0]), corner_angle=float(corner_errors[1]),
        position_tolerance=position_tolerance, orientation_tolerance=orientation_tolerance,
        feed_mean=float(speed[moving].mean()) if moving.any() else 0.0,
        feed_min=float(np.percentile(speed[moving], 1)) if moving.any() else 0.0,
        feed_programmed=float(programmed.max()) if len(programmed) else float("nan"),
        blended_corners=blended, exact_stops=program.move_count - 1 - blended,
        joints=joint_reports, violations=violations)


def format_report(report: ProgramReport) -> list[str]:
    """A compact human table of one report."""
    out = [f"{report.program}  on {report.machine}: {'ok' if report.ok else 'FAILED'}",
           f"  cycle {report.cycle_time:.4f} s, {report.samples} samples, {report.blended_corners} corners blended, "
           f"{report.exact_stops} exact stops; feed mean {report.feed_mean:.2f} mm/s, "
           f"min {report.feed_min:.2f} mm/s (1st percentile), programmed {report.feed_programmed:.2f} mm/s",
           f"  tool tip  {report.tip_deviation:.4f} mm (tol {report.position_tolerance:g}) at line "
           f"{report.tip_deviation_line}; corner distance {report.corner_distance:.4f} mm",
           f"  tool axis {report.axis_deviation:.5f} rad (tol {report.orientation_tolerance:g}) at line "
           f"{report.axis_deviation_line}; corner angle {report.corner_angle:.5f} rad",
           f"  {'joint':<5} {'velocity':>10} {'%':>6} {'accel':>10} {'%':>6} {'jerk':>11} {'%':>6}  range used"]
    for jr in report.joints:
        p = jr.peaks
        out.append(f"  {jr.joint:<5} {p['velocity']['peak']:>10.4g} {100 * p['velocity']['ratio']:>6.1f} "
                   f"{p['acceleration']['peak']:>10.4g} {100 * p['acceleration']['ratio']:>6.1f} "
                   f"{p['jerk']['peak']:>11.5g} {100 * p['jerk']['ratio']:>6.1f}  "
                   f"{jr.range_used[0]:.3f}..{jr.range_used[1]:.3f} {jr.unit}")
    out += [f"  VIOLATION {v}" for v in report.violations]
    return out


def junit_xml(reports: list[tuple[str, ProgramReport | None, str | None]]) -> str:
    """JUnit XML: one test case per program; failures carry the violations, errors bad input."""
    from xml.sax.saxutils import escape, quoteattr

    failures = sum(1 for _, r, e in reports if r is not None and not r.ok)
    errors = sum(1 for _, r, e in reports if r is None)
    cases = []
    for name, report, error in reports:
        body = ""
        if report is None:
            body = f"<error message={quoteattr(error or '')}>{escape(error or '')}</error>"
        elif not report.ok:
            body = (f"<failure message={quoteattr(report.violations[0])}>"
                    f"{escape(chr(10).join(report.violations))}</failure>")
        time = 0.0 if report is None else report.cycle_time
        cases.append(f'  <testcase classname="fircnc.report" name={quoteattr(name)} time="{time:.4f}">{body}</testcase>')
    return (f'<?xml version="1.0" encoding="utf-8"?>\n<testsuite name="fircnc report" tests="{len(reports)}" '
            f'failures="{failures}" errors="{errors}">\n' + "\n".join(cases) + "\n</testsuite>\n")
