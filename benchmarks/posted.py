"""Planning time of posted-style programs on machine files written as a user would write them.

    python benchmarks/posted.py [--seeds 0 1 2 ...] [--code CHECKOUT]

Each seed draws one program as CAM posts write them (a Fanuc-style header, 20-80 blocks: G1
moves of 0.05-15 mm with tool vectors tilted up to 0.5 rad, feeds F100-F6000, rapids, G61 /
G64 P Q / G9 / M0 / G4 stops, canned drilling cycles, a 3+2 plane with G68.2 and G53.1, arcs),
and plans it on one of the machines in ``benchmarks/machines/`` (seed mod 4: a C/A fork head
at 2 kHz with three filters, an A/B head at +-40 deg, an A/C table with offset axes at 4 kHz
and 0.01 mm, an A head over a C table), in corner mode for even seeds // 4, contour for odd;
each in a fresh process, so its peak RSS is its own. Prints a Markdown table: servo rate,
moves, samples, cycle time, wall time of planning (inverse kinematics, feed scaling and the
measured repair included), samples and trajectory seconds per wall second, peak RSS.
``--code`` plans with the fircnc of another checkout (an older commit's worktree, say).
These are the programs whose long, slow moves and rapids make windows of up to the sample
budget: the raster of ``throughput.py`` makes small ones.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MACHINES = ["head-ac", "head-ab", "table-ac-off", "mixed-ac"]


def posted_program(seed: int) -> str:
    """A random program as a CAM post writes one (module docstring), the same for a seed."""
    rng = np.random.default_rng(seed)
    lines = ["%", "O1000", "G21 G90 G94 G17", "G0 X0 Y0 Z20 I0 J0 K1", "M3 S8000", "G1 Z0 F600 M8"]
    pos = np.zeros(3)
    for _ in range(int(rng.integers(20, 80))):
        r = rng.random()
        prev = pos.copy()
        step = rng.uniform(0.05, 15) * rng.choice([-1, 1], 3) * (rng.random(3) < 0.7)
        pos = np.clip(pos + step, -60, 60)
        pos[2] = np.clip(pos[2], -10, 30)
        tilt = rng.uniform(0, 0.5) if rng.random() < 0.6 else 0.0
        azimuth = rng.uniform(-3.1, 3.1)
        o = [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)]
        xyz = f"X{pos[0]:.3f} Y{pos[1]:.3f} Z{pos[2]:.3f}"
        ijk = f" I{o[0]:.5f} J{o[1]:.5f} K{o[2]:.5f}" if rng.random() < 0.7 else ""
        extra = ""
        if r < 0.08:
            lines.append(f"G0 {xyz}{ijk}")
            continue
        if r < 0.12:
            lines.append("G61")
        elif r < 0.17:
            lines.append(f"G64 P{rng.uniform(0.005, 0.3):.3f}"
                         + (f" Q{rng.uniform(0.001, 0.05):.4f}" if rng.random() < 0.5 else ""))
        elif r < 0.20:
            extra = " M0" if rng.random() < 0.5 else " M8"
        elif r < 0.23:
            lines.append(f"G4 P{rng.uniform(0, 0.5):.2f}")
        elif r < 0.26:
            extra = " G9"
        elif r < 0.29:  # a canned drilling cycle of two holes
            z0 = pos[2]
            lines.append(f"G0 Z{z0 + 5:.3f}")
            lines.append(f"G{rng.choice([98, 99])} G{rng.choice([81, 82, 83, 73, 85, 89])} X{pos[0]:.3f} "
                         f"Y{pos[1]:.3f} Z{z0 - rng.uniform(1, 8):.3f} R{z0 + 1:.3f} Q{rng.uniform(0.5, 3):.2f} "
                         f"P{rng.uniform(0, 0.3):.2f} F{int(rng.choice([100, 300]))}")
            lines += [f"X{pos[0] + 5:.3f}", "G80", f"G0 Z{z0 + 5:.3f}"]
            pos[2], pos[0] = z0 + 5, pos[0] + 5
            continue
        elif r < 0.31 and "G68.2" not in "".join(lines[-30:]):  # a 3+2 plane
            lines.append(f"G0 Z{pos[2] + 10:.3f}")
            lines.append(f"G68.2 X{pos[0]:.3f} Y{pos[1]:.3f} Z{pos[2]:.3f} I{rng.uniform(-90, 90):.1f} "
                         f"J{rng.uniform(0, 30):.1f} K0")
            lines += ["G53.1", "G0 X0 Y0 Z10", "G1 Z0 F300", "G1 X5 Y0 F1200", "G2 X10 Y0 R2.5", "G0 Z10", "G69",
                      "G0 X{:.3f} Y{:.3f} Z{:.3f} I0 J0 K1".format(*pos)]
            continue
        elif r < 0.33:  # a half circle
            radius = rng.uniform(1, 10)
            pos = prev.copy()
            lines.append(f"G{rng.choice([2, 3])} X{pos[0] + radius:.3f} Y{pos[1]:.3f} I{radius / 2:.3f} J0 "
                         f"F{int(rng.choice([300, 1200, 3000]))}")
            pos[0] += radius
            continue
        lines.append(f"G1 {xyz}{ijk} F{int(rng.choice([100, 600, 1800, 6000]))}{extra}")
    lines += ["G0 Z50", "M5 M9", "M30"]
    return "\n".join(lines) + "\n"


def one(seed: int) -> dict:
    """Plan the program of ``seed`` (module docstring) and measure it."""
    from fircnc.errors import FircncError
    from fircnc.machine import load_machine
    from fircnc.pipeline import interpolate

    machine = load_machine(ROOT / "benchmarks" / "machines" / f"{MACHINES[seed % 4]}.yaml")
    mode = ("corner", "contour")[seed // 4 % 2]
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"posted-{seed}.nc"
        path.write_text(posted_program(seed))
        t0 = time.perf_counter()
        try:
            run = interpolate(path, machine, tolerance_mode=mode)
        except FircncError as exc:
            return {"error": str(exc).replace(str(path), f"posted-{seed}.nc")}
        wall = time.perf_counter() - t0
    return {"machine": machine.name, "rate": machine.controller.servo_rate, "mode": mode,
            "moves": run.program.move_count, "samples": len(run.trajectory.t), "cycle": run.result.plan.duration,
            "plan": wall, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    parser.add_argument("--code", type=Path, default=ROOT, help="checkout whose fircnc plans (default: this one)")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one is not None:
        sys.path.insert(0, str(args.code.resolve()))
        print(json.dumps(one(args.one)))
        return
    print(f"fircnc of {args.code.resolve()}; {platform.machine()}, Python {platform.python_version()}")
    print()
    print("| seed | machine | servo Hz | mode | moves | samples | cycle s | plan s | samples/s | real-time factor "
          "| peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    total_samples = total_plan = 0.0
    for seed in args.seeds:
        done = subprocess.run([sys.executable, __file__, "--one", str(seed), "--code", str(args.code)],
                              capture_output=True, text=True, check=True)
        r = json.loads(done.stdout.strip().splitlines()[-1])
        if "error" in r:
            print(f"| {seed} | {MACHINES[seed % 4]} | | | | | | | | error: {r['error']} | |")
            continue
        total_samples += r["samples"]
        total_plan += r["plan"]
        print(f"| {seed} | {r['machine']} | {r['rate']:g} | {r['mode']} | {r['moves']} | {r['samples']} | "
              f"{r['cycle']:.3f} | {r['plan']:.1f} | {r['samples'] / r['plan']:,.0f} | "
              f"{r['cycle'] / r['plan']:.1f} | {r['rss_mb']:.0f} |", flush=True)
    if total_plan:
        print(f"\nall: {total_samples:.0f} samples in {total_plan:.1f} s of planning, "
              f"{total_samples / total_plan:,.0f} samples/s")


if __name__ == "__main__":
    main()
