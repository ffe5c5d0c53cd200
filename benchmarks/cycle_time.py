"""Cycle time of every sample program: exact stop (G61), the paper's corner mode, contour mode,
contour mode with filter delays matched to the machine (fir: auto), and Ruckig's time-optimal
jerk-limited exact stop in joint space as the reference.

    python benchmarks/cycle_time.py [-m MACHINE]

Prints a Markdown table. Errors and limit ratios are measured on the servo samples. Ruckig
(`pip install ruckig`, a benchmark-only extra) plans each move rest to rest between the joint
values of its end points, phase-synchronised (all joints on one straight line in joint space);
"Ruckig path off the line" is how far that joint-space line takes the tool tip from the
programmed line (forward kinematics of the joint-linear path), the tolerance it does not keep.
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


def ruckig_exact_stop(machine, program) -> float | None:
    try:
        from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory
    except ImportError:
        return None
    q = inverse_kinematics(machine, program.tip, program.axis)
    limits = machine.limit_table()
    dofs = q.shape[1]
    otg = Ruckig(dofs)
    total = 0.0
    for a, b in zip(q[:-1], q[1:]):
        inp = InputParameter(dofs)
        inp.current_position, inp.target_position = a.tolist(), b.tolist()
        inp.current_velocity = inp.current_acceleration = [0.0] * dofs
        inp.target_velocity = inp.target_acceleration = [0.0] * dofs
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = (limits[:, i].tolist() for i in range(3))
        inp.synchronization = Synchronization.Phase
        traj = Trajectory(dofs)
        if otg.calculate(inp, traj) not in (Result.Working, Result.Finished):
            return float("nan")
        total += traj.duration
    return total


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
          "| Ruckig exact stop s | Ruckig path off the line mm | auto vs G61 | auto vs corner | auto vs Ruckig |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for path in sorted((ROOT / "samples").glob("*.nc")):
        if path.stem.endswith("_fails"):
            continue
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
        ruck = ruckig_exact_stop(machine, interp.program)
        ruck_text = "n/a | n/a" if ruck is None else f"{ruck:.3f} | {joint_line_deviation(machine, interp.program):.3f}"
        versus = "n/a" if ruck is None else f"{100 * (1 - auto[0] / ruck):+.0f} %"
        fir = "/".join(f"{d * 1e3:.0f}" for d in delays)
        print(f"| {path.name} | {interp.program.move_count} | {exact[0]:.3f} | {corner[0]:.3f} | "
              f"{corner[1]:.3f} / {corner[2]:.4f} / {corner[3]:.3f} | {contour[0]:.3f} | "
              f"{contour[1]:.3f} / {contour[2]:.4f} / {contour[3]:.3f} | {auto[0]:.3f} ({fir}) | "
              f"{auto[1]:.3f} / {auto[2]:.4f} / {auto[3]:.3f} | {ruck_text} | "
              f"{100 * (1 - auto[0] / exact[0]):+.0f} % | {100 * (1 - auto[0] / corner[0]):+.1f} % | {versus} |",
              flush=True)


if __name__ == "__main__":
    main()
