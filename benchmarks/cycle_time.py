"""Cycle time of every sample program: exact stop (G61), the paper's corner mode, contour mode,
contour mode with filter delays matched to the machine (fir: auto), and Ruckig's time-optimal
jerk-limited exact stop in joint space as the reference.

    python benchmarks/cycle_time.py [-m MACHINE]

Prints a Markdown table. Errors and limit ratios are measured on the servo samples. Ruckig
(`pip install ruckig`, a benchmark-only extra) plans each move rest to rest between the joint
values of its end points, phase-synchronised (all joints on one straight line in joint space),
twice: at the joint limits alone, which lets the tool tip run faster than the programmed feed
F ("tip speed / F", its peak relative to the workpiece), and at F (each joint's velocity
limit lowered so the tip's speed on that joint-space line never exceeds F, as fircnc's does).
"Ruckig path off the line" is how far that joint-space line takes the tool tip from the
programmed line (forward kinematics of the joint-linear path), the tolerance it does not keep.
"Ruckig on the line" is that exact stop at equal tolerances: each move cut into the fewest
pieces whose joint-space lines keep the tool tip and axis within the program's tolerances of
the programmed line and axis (as the issue asks: "phase-synchronised so the tool stays on the
line"), every piece rest to rest, at F and at the joint limits alone.
"Velocity bound on the lines" is the time of the programmed lines at the joint velocity limits
and programmed feeds alone, each point of the path as fast as the slowest joint allows
(no acceleration, jerk or stops): no plan that follows the lines (any tolerance-sized
blend aside) can be faster than it, fircnc's and a Cartesian-line exact stop included.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fircnc.errors import FircncError  # noqa: E402
from fircnc.gcode_words import written_for  # noqa: E402
from fircnc.kinematics import inverse_kinematics  # noqa: E402
from fircnc.machine import load_machine  # noqa: E402
from fircnc.pipeline import interpolate  # noqa: E402


def joint_line_deviation(machine, program) -> float:
    """Largest tool-tip distance (mm) from the programmed polyline of the path a phase-synchronised
    joint-space planner follows: each move a straight line in joint space (whatever its timing)."""
    from fircnc.kinematics import forward_kinematics
    from fircnc.measure import segment_projection

    q = inverse_kinematics(machine, program.tip, program.axis)
    s = np.linspace(0.0, 1.0, 201)[:, None]
    worst = 0.0
    for k, (a, b) in enumerate(zip(q[:-1], q[1:])):
        tip, _ = forward_kinematics(machine, (1 - s) * a + s * b)
        n = len(tip)
        _, d = segment_projection(tip, np.repeat(program.tip[k:k + 1], n, 0), np.repeat(program.tip[k + 1:k + 2], n, 0))
        worst = max(worst, float(d.max()))
    return worst


def along_moves(program, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Tool tips (mm) and unit axes on ``points`` steps of each move from its start point, the
    program's end appended (tip and Q = P + O linear, as the planner interpolates)."""
    s = np.arange(points)[:, None] / points

    def along(way: np.ndarray) -> np.ndarray:
        inner = way[:-1, None, :] + np.diff(way, axis=0)[:, None, :] * s
        return np.concatenate([inner.reshape(-1, 3), way[-1:]])

    tip = along(program.tip)
    axis = along(program.tip + program.axis) - tip
    return tip, axis / np.linalg.norm(axis, axis=1, keepdims=True)


def line_velocity_bound(machine, program, cone: float, points: int = 400) -> float:
    """Time (s) to run the programmed lines with every joint velocity within its limit and the
    tool tip within the programmed feed: the integral over the path of the largest of
    |dq_j/ds| / V_j and 1 / F, on ``points`` steps per move (tip and Q = P + O linear, as
    the planner interpolates; the free axis bridged within ``cone`` rad of a singularity)."""
    tip, axis = along_moves(program, points)
    q = inverse_kinematics(machine, tip, axis, singular_cone=cone)
    step_time = np.abs(np.diff(q, axis=0)) / machine.limit_table()[:, 0]
    length = np.linalg.norm(np.diff(tip, axis=0), axis=1)
    feed = np.repeat(np.where(program.rapid | ~np.isfinite(program.feed), np.inf, program.feed), points)
    return float(np.maximum(step_time.max(axis=1), length / feed).sum())


def joint_line_tip_speed(machine, a: np.ndarray, b: np.ndarray, points: int = 201) -> float:
    """Largest |dP/du| (mm) of the tool tip in the workpiece along the joint-space line
    q = a + u (b - a), u from 0 to 1: the tip speed is this times du/dt."""
    from fircnc.kinematics import forward_kinematics

    u = np.linspace(0.0, 1.0, points)[:, None]
    tip, _ = forward_kinematics(machine, (1 - u) * a + u * b)
    return float(np.linalg.norm(np.diff(tip, axis=0), axis=1).max() * (points - 1))


def ruckig_rest_to_rest(machine, pieces, obey_feed: bool) -> tuple[float, float] | None:
    """Total time (s) of Ruckig's time-optimal jerk-limited rest-to-rest motions in joint space,
    phase-synchronised, at the joint limits, for ``pieces``: (a, b, feed) with joint values a, b
    (mm, rad) and the programmed feed (mm/s; nan for a rapid). With ``obey_feed`` each joint's
    velocity limit becomes min(V_j, |dq_j| F / max |dP/du|), which caps the tool tip's speed
    relative to the workpiece at F on the joint-space line. Also returns the largest ratio of
    the tool tip's speed (sampled at 1 kHz) to F. None without the ruckig package."""
    from fircnc.kinematics import forward_kinematics

    try:
        from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory
    except ImportError:
        return None
    limits = machine.limit_table()
    dofs = limits.shape[0]
    otg = Ruckig(dofs)
    total, speed_ratio = 0.0, 0.0
    for a, b, feed in pieces:
        velocity = limits[:, 0].copy()
        if obey_feed and np.isfinite(feed):
            tip_speed = joint_line_tip_speed(machine, a, b)
            if tip_speed > 1e-9:
                velocity = np.minimum(velocity, np.maximum(np.abs(b - a) * feed / tip_speed, 1e-9))
        inp = InputParameter(dofs)
        inp.current_position, inp.target_position = a.tolist(), b.tolist()
        inp.current_velocity = inp.current_acceleration = [0.0] * dofs
        inp.target_velocity = inp.target_acceleration = [0.0] * dofs
        inp.max_velocity = velocity.tolist()
        inp.max_acceleration, inp.max_jerk = limits[:, 1].tolist(), limits[:, 2].tolist()
        inp.synchronization = Synchronization.Phase
        traj = Trajectory(dofs)
        if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
            return float("nan"), float("nan")
        total += traj.duration
        if np.isfinite(feed) and traj.duration > 0:
            times = np.linspace(0.0, traj.duration, max(int(traj.duration * 1000), 2) + 1)
            tip, _ = forward_kinematics(machine, np.array([traj.at_time(t)[0] for t in times]))
            speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) / np.diff(times)
            speed_ratio = max(speed_ratio, float(speed.max()) / feed)
    return total, speed_ratio


def move_feeds(program) -> np.ndarray:
    """Programmed feed of each move, mm/s; nan for a rapid (or no feed)."""
    return np.where(program.rapid | ~np.isfinite(program.feed), np.nan, program.feed)


def ruckig_exact_stop(machine, program, obey_feed: bool) -> tuple[float, float] | None:
    """Ruckig's rest-to-rest motion (:func:`ruckig_rest_to_rest`) per programmed move, between the
    joint values of its end points: each move a straight line in joint space."""
    q = inverse_kinematics(machine, program.tip, program.axis)
    return ruckig_rest_to_rest(machine, zip(q[:-1], q[1:], move_feeds(program)), obey_feed)


def joint_line_errors(machine, a: np.ndarray, b: np.ndarray, tip0: np.ndarray, tip1: np.ndarray,
                      q0: np.ndarray, q1: np.ndarray, points: int = 21) -> tuple[float, float]:
    """Largest tool-tip distance (mm) from the programmed segment tip0-tip1 and tool-axis angle
    (rad) from the programmed axis there (Q = P + O linear, at the nearest point's parameter; a
    turn in place, tip0 = tip1: from the arc its axis turns on) of the joint-space line from a
    to b (mm, rad), on ``points`` points."""
    from fircnc.kinematics import forward_kinematics
    from fircnc.measure import angle_between, arc_angle, segment_projection

    u = np.linspace(0.0, 1.0, points)[:, None]
    tip, axis = forward_kinematics(machine, (1 - u) * a + u * b)
    s, distance = segment_projection(tip, np.repeat(tip0[None], points, 0), np.repeat(tip1[None], points, 0))
    if float(np.linalg.norm(tip1 - tip0)) <= 1e-9:
        ends = [np.repeat((q - p)[None], points, 0) for q, p in ((q0, tip0), (q1, tip1))]
        return float(distance.max()), float(arc_angle(axis, *ends).max())
    programmed = (q0 - tip0) + s[:, None] * ((q1 - tip1) - (q0 - tip0))
    return float(distance.max()), float(angle_between(axis, programmed).max())


def path_tolerance(programmed: np.ndarray, default: float) -> np.ndarray:
    """Per-move path tolerance: the program's (G64 P / Q) where it sets a positive one, else the
    command-line or machine default (G61 and G9 stop at corners; they do not tighten the path)."""
    return np.where(np.isfinite(programmed) & (programmed > 0), programmed, default)


def tolerance_pieces(machine, program, position_tolerance: np.ndarray, orientation_tolerance: np.ndarray,
                     cone: float, points: int = 64) -> tuple[list, float, float]:
    """Each move cut into the fewest pieces (on a grid of ``points`` steps per move) whose
    joint-space lines keep the tool tip within ``position_tolerance`` (mm) of the programmed
    line and the tool axis within ``orientation_tolerance`` (rad) of the programmed axis, as
    (a, b, feed) for :func:`ruckig_rest_to_rest`; also the worst tip and axis errors left
    (a single step still over its tolerance is kept). The free axis is bridged within ``cone``
    rad of a singularity, as fircnc's inverse kinematics does."""
    q_way = program.tip + program.axis
    tip, axis = along_moves(program, points)
    joints = inverse_kinematics(machine, tip, axis, singular_cone=cone)
    feeds = move_feeds(program)
    pieces, worst_tip, worst_axis = [], 0.0, 0.0
    for k in range(program.move_count):
        ends = (program.tip[k], program.tip[k + 1], q_way[k], q_way[k + 1])

        def errors(i: int, j: int) -> tuple[float, float]:
            return joint_line_errors(machine, joints[i], joints[j], *ends)

        def within(i: int, j: int) -> bool:
            tip_err, axis_err = errors(i, j)
            return tip_err <= position_tolerance[k] and axis_err <= orientation_tolerance[k]

        i, end = k * points, (k + 1) * points
        while i < end:
            # the farthest grid point the joint-space line from i reaches within the tolerances
            # (binary search: a longer line strays further); greedy longest reach is fewest pieces
            low, high = i + 1, end
            if not within(i, high):
                while high - low > 1:
                    middle = (low + high) // 2
                    low, high = (middle, high) if within(i, middle) else (low, middle)
                high = low
            tip_err, axis_err = errors(i, high)
            pieces.append((joints[i], joints[high], feeds[k]))
            worst_tip, worst_axis = max(worst_tip, tip_err), max(worst_axis, axis_err)
            i = high
    return pieces, worst_tip, worst_axis


def run(path: Path, machine, mode: str, tolerance: float | None = None, fir=None):
    start = time.perf_counter()
    interp = interpolate(path, machine, tolerance_mode=mode, position_tolerance=tolerance, fir_delays=fir)
    wall = time.perf_counter() - start
    r = interp.result
    worst = max(interp.peaks(), key=lambda p: p.ratio)
    return r.plan.duration, r.tip_error.max(), r.axis_error.max(), worst.ratio, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-m", "--machine", default="trunnion-ac")
    args = parser.parse_args()
    machine = load_machine(args.machine)
    print(f"machine {machine.name}; {platform.processor() or platform.machine()}, Python {platform.python_version()}")
    print()
    print("| program | moves | exact stop s | corner s | corner tip mm / axis rad / limit | contour s "
          "| contour tip mm / axis rad / limit | auto s (FIR ms) | auto tip mm / axis rad / limit "
          "| velocity bound on the lines s | Ruckig exact stop s (tip speed / F) | Ruckig at F s "
          "| Ruckig path off the line mm | Ruckig on the line s at F / at the limits (pieces; tip mm / axis rad) "
          "| auto vs G61 | auto vs corner | auto vs Ruckig | auto vs Ruckig at F | auto vs Ruckig on the line at F |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in sorted((ROOT / "samples").glob("*.nc")):
        if path.stem.endswith("_fails"):
            continue
        if machine.name not in (written_for(path) or [machine.name]):
            continue  # a sample for other machines (its header names them)
        try:
            exact = run(path, machine, "corner", tolerance=0.0)
            corner = run(path, machine, "corner")
            contour = run(path, machine, "contour")
            auto = run(path, machine, "contour", fir="auto")
            delays = interpolate(path, machine, fir_delays="auto").options.fir_delays
        except FircncError as exc:
            print(f"| {path.name} | {exc} |")
            continue
        interp = interpolate(path, machine, position_tolerance=0.0)
        ruck = ruckig_exact_stop(machine, interp.program, obey_feed=False)
        at_feed = ruckig_exact_stop(machine, interp.program, obey_feed=True)
        prog, opts = interp.program, interpolate(path, machine).options
        pieces, piece_tip, piece_axis = tolerance_pieces(
            machine, prog, path_tolerance(prog.position_tolerance, opts.position_tolerance),
            path_tolerance(prog.orientation_tolerance, opts.orientation_tolerance),
            opts.cone(np.array([opts.orientation_tolerance])))
        on_line = ruckig_rest_to_rest(machine, pieces, obey_feed=True)
        on_line_limits = ruckig_rest_to_rest(machine, pieces, obey_feed=False)
        ruck_text = ("n/a | n/a | n/a | n/a" if ruck is None else
                     f"{ruck[0]:.3f} ({ruck[1]:.2f}) | {at_feed[0]:.3f} | {joint_line_deviation(machine, prog):.3f} | "
                     f"{on_line[0]:.3f} / {on_line_limits[0]:.3f} ({len(pieces)}; {piece_tip:.3f} / {piece_axis:.4f})")
        versus = ("n/a | n/a | n/a" if ruck is None else
                  f"{100 * (1 - auto[0] / ruck[0]):+.0f} % | {100 * (1 - auto[0] / at_feed[0]):+.0f} % | "
                  f"{100 * (1 - auto[0] / on_line[0]):+.0f} %")
        fir = "/".join(f"{d * 1e3:.0f}" for d in delays)
        bound = line_velocity_bound(machine, interp.program, interp.options.cone(np.array([interp.options.orientation_tolerance])))
        print(f"| {path.name} | {interp.program.move_count} | {exact[0]:.3f} | {corner[0]:.3f} | "
              f"{corner[1]:.3f} / {corner[2]:.4f} / {corner[3]:.3f} | {contour[0]:.3f} | "
              f"{contour[1]:.3f} / {contour[2]:.4f} / {contour[3]:.3f} | {auto[0]:.3f} ({fir}) | "
              f"{auto[1]:.3f} / {auto[2]:.4f} / {auto[3]:.3f} | {bound:.3f} | {ruck_text} | "
              f"{100 * (1 - auto[0] / exact[0]):+.0f} % | {100 * (1 - auto[0] / corner[0]):+.1f} % | {versus} |",
              flush=True)


if __name__ == "__main__":
    main()
