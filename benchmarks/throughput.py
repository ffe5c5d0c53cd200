"""Throughput of fircnc on CAM-like programs (a wavy raster of short moves with a tilting tool).

    python benchmarks/throughput.py [--sizes 1000 10000] [--machine trunnion-ac]

Per size, in a fresh process each, through the streaming engine (``fircnc.stream``, windows of
moves): moves, servo samples, windows and the most passes one took, wall time of planning with
inverse kinematics (feed scaling and the measured repair passes included), samples per second,
real-time factor (trajectory seconds per wall second of planning), time in the CSV writer and
CSV samples per second end to end, MCAP writer time, peak RSS of the streaming run; for programs up to
10 000 moves also one closed-form evaluation plus inverse kinematics of the final plan, and the
same plan's samples computed the naive way (numpy.convolve of the pulse train at the servo rate,
then inverse kinematics one sample at a time), with the speed ratio. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def one(size: int, machine_name: str, reference_limit: int = 10000) -> dict:
    """Measure one size in a temporary folder, removed afterwards (the CSV of 1,000,000 moves is 19 GB)."""
    folder = Path(tempfile.mkdtemp())
    try:
        return _measure(size, machine_name, reference_limit, folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _measure(size: int, machine_name: str, reference_limit: int, folder: Path) -> dict:
    import fircnc
    from fircnc.fir import FirChain
    from fircnc.engine import prepare_pieces
    from fircnc.gcode import iter_program, join_programs
    from fircnc.kinematics import inverse_kinematics
    from fircnc.machine import load_machine
    from fircnc.programs import moves_to_gcode, wavy_raster
    from fircnc.trajectory import Plan, poses, sample_times
    from fircnc.writers import open_sink

    machine = load_machine(machine_name)
    tip, axis = wavy_raster(size, step=0.5)
    program_path = folder / "raster.nc"
    program_path.write_text("\n".join(moves_to_gcode(tip, axis, 1800)) + "\n")
    del tip, axis
    rate = machine.controller.servo_rate
    keep = size <= reference_limit  # the whole plan is kept (and the naive scheme run) only for these
    parts: dict[str, list] = {"start": [], "pulse": [], "overlap": []}
    write = {"csv": 0.0, "mcap": 0.0}
    samples = 0
    t0 = time.perf_counter()
    planned = fircnc.stream(program_path, machine)
    with open_sink(folder / "out.csv", machine, rate) as csv_sink, \
            open_sink(folder / "out.mcap", machine, rate) as mcap_sink:
        for block in planned:
            samples += len(block.t)
            t1 = time.perf_counter()
            csv_sink.write(block)
            t2 = time.perf_counter()
            if keep:
                mcap_sink.write(block)
                for name in parts:
                    parts[name].append(getattr(block, name))
            write["csv"] += t2 - t1
            write["mcap"] += time.perf_counter() - t2
    total = time.perf_counter() - t0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # the streaming run's peak
    s = planned.summary
    out = {"moves": size, "samples": samples, "plan": total - write["csv"] - write["mcap"], "csv": write["csv"],
           "mcap": write["mcap"] if keep else float("nan"), "duration": s.duration, "windows": s.windows,
           "passes": s.passes, "rss_mb": rss,
           "sample_ik": float("nan"), "naive": float("nan"), "drift": float("nan")}
    if not keep:
        return out
    # the final plan evaluated once more in closed form with inverse kinematics, and the naive scheme
    opts = planned.options
    program = None  # as planned: each piece read prepared (collinear runs merged), as the stream does
    for piece in prepare_pieces(iter_program(program_path, machine), machine, opts):
        program = piece if program is None else join_programs(program, piece)
    plan = Plan(np.hstack([program.tip, program.tip + opts.tool_offset * program.axis]),
                *(np.concatenate(parts[name]) for name in ("start", "pulse", "overlap")),
                FirChain(opts.fir_delays), opts.tool_offset, program.move_lines, program.feed)
    t3 = time.perf_counter()
    t = sample_times(plan.duration, rate)
    p, o = poses(plan, t)
    inverse_kinematics(machine, p, o)
    out["sample_ik"] = time.perf_counter() - t3
    t5 = time.perf_counter()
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
    out["naive"] = (t6 - t5) + (t7 - t6) * n / probe
    out["drift"] = float(np.abs(pq[-1, :3] - program.tip[-1]).max())
    return out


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
    print("| moves | samples | windows (passes) | plan + IK s | samples/s planned | real-time factor | CSV s | "
          "CSV end to end samples/s | MCAP s | peak RSS MB | closed form + IK s | samples/s | naive s | "
          "naive / closed form | naive end drift mm |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for size in args.sizes:
        out = subprocess.run([sys.executable, __file__, "--one", str(size), "--machine", args.machine],
                             capture_output=True, text=True)
        if out.returncode != 0:
            last = (out.stderr.strip().splitlines() or ["(no message)"])[-1]
            print(f"| {size} | failed: {last} |", flush=True)
            continue
        r = json.loads(out.stdout)
        print(f"| {r['moves']} | {r['samples']} | {r['windows']} ({r['passes']}) | {r['plan']:.1f} | "
              f"{r['samples'] / r['plan']:,.0f} | {r['duration'] / r['plan']:.1f} | {r['csv']:.2f} | "
              f"{r['samples'] / (r['plan'] + r['csv']):,.0f} | {r['mcap']:.1f} | {r['rss_mb']:.0f} | "
              f"{r['sample_ik']:.2f} | {r['samples'] / r['sample_ik']:,.0f} | {r['naive']:.1f} | "
              f"{r['naive'] / r['sample_ik']:.0f}x | {r['drift']:.2g} |", flush=True)


if __name__ == "__main__":
    main()
