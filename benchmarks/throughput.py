"""Throughput of fircnc on CAM-like programs (a wavy raster of short moves with a tilting tool).

    python benchmarks/throughput.py [--sizes 1000 10000] [--machine trunnion-ac]

Per size, in a fresh process each: moves, servo samples, wall time of the full plan (feed
scaling and the measured repair passes included), of one closed-form evaluation plus inverse
kinematics of the final plan, of the CSV and MCAP writers, samples per second, the real-time
factor (trajectory seconds per wall second of planning), peak RSS, and the same plan's samples
computed the naive way (numpy.convolve of the pulse train at the servo rate, then inverse
kinematics one sample at a time) with the speed ratio. Prints a Markdown table.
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
sys.path.insert(0, str(ROOT))


def one(size: int, machine_name: str) -> dict:
    from fircnc.gcode import parse_program
    from fircnc.kinematics import inverse_kinematics
    from fircnc.machine import load_machine
    from fircnc.engine import plan_program
from fircnc.planner import PlanOptions
    from fircnc.programs import moves_to_gcode, wavy_raster
    from fircnc.trajectory import poses, sample_times
    from fircnc.writers.csv import write_csv
    from fircnc.writers.mcap import write_mcap

    machine = load_machine(machine_name)
    tip, axis = wavy_raster(size, step=0.5)
    folder = Path(tempfile.mkdtemp())
    program_path = folder / "raster.nc"
    program_path.write_text("\n".join(moves_to_gcode(tip, axis, 1800)) + "\n")
    t0 = time.perf_counter()
    program = parse_program(program_path, machine)
    t1 = time.perf_counter()
    result = plan_program(program, machine, PlanOptions.for_machine(machine))
    t2 = time.perf_counter()
    plan = result.plan
    t = sample_times(plan.duration, machine.controller.servo_rate)
    p, o = poses(plan, t)
    inverse_kinematics(machine, p, o)
    t3 = time.perf_counter()
    write_csv(result.trajectory, machine, folder / "out.csv")
    t4 = time.perf_counter()
    mcap_time = float("nan")
    if size <= 20000:
        write_mcap(result.trajectory, machine, folder / "out.mcap")
        mcap_time = time.perf_counter() - t4
    # naive reference on the same plan: discrete convolution, then per-sample IK (on a subset)
    t5 = time.perf_counter()
    rate = machine.controller.servo_rate
    n = len(t)
    vel = np.zeros((n, 6))
    disp = plan.displacement
    for k in range(len(plan.pulse)):
        i0 = int(round(plan.start[k] * rate))
        i1 = max(i0 + 1, int(round((plan.start[k] + plan.pulse[k]) * rate)))
        vel[i0:min(i1, n)] += disp[k] / ((i1 - i0) / rate)
    for delay in plan.fir.delays:
        width = int(round(delay * rate))
        kernel = np.ones(width) / width
        vel = np.column_stack([np.convolve(vel[:, c], kernel)[:n] for c in range(6)])
    pq = plan.waypoints[0] + np.cumsum(vel, axis=0) / rate
    probe = min(n, 2000)
    t6 = time.perf_counter()
    axis_n = pq[:probe, 3:] - pq[:probe, :3]
    for i in range(probe):
        inverse_kinematics(machine, pq[i:i + 1, :3], axis_n[i:i + 1])
    t7 = time.perf_counter()
    naive = (t6 - t5) + (t7 - t6) * n / probe
    drift = float(np.abs(pq[-1, :3] - program.tip[-1]).max())
    return {"moves": program.move_count, "samples": n, "parse": t1 - t0, "plan": t2 - t1, "sample_ik": t3 - t2,
            "csv": t4 - t3, "mcap": mcap_time, "duration": plan.duration, "naive": naive, "drift": drift,
            "passes": result.passes, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000])
    parser.add_argument("--machine", default="trunnion-ac")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one(args.one, args.machine)))
        return
    print(f"machine {args.machine}; {platform.machine()}, {platform.python_version()}, "
          f"{len(__import__('os').sched_getaffinity(0))} cores")
    print()
    print("| moves | samples | plan s (passes) | samples/s planned | real-time factor | closed form + IK s | "
          "samples/s | CSV s | MCAP s | peak RSS MB | naive s | naive / closed form | naive end drift mm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for size in args.sizes:
        out = subprocess.run([sys.executable, __file__, "--one", str(size), "--machine", args.machine],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout)
        print(f"| {r['moves']} | {r['samples']} | {r['plan']:.2f} ({r['passes']}) | {r['samples'] / r['plan']:,.0f} | "
              f"{r['duration'] / r['plan']:.0f} | {r['sample_ik']:.3f} | {r['samples'] / r['sample_ik']:,.0f} | "
              f"{r['csv']:.3f} | {r['mcap']:.2f} | {r['rss_mb']:.0f} | {r['naive']:.2f} | "
              f"{r['naive'] / r['sample_ik']:.0f}x | {r['drift']:.2g} |")


if __name__ == "__main__":
    main()
