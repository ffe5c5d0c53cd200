"""Cycle time of every sample program at tighter tool-tip tolerances, in contour and corner mode.

    python benchmarks/tolerances.py [-m MACHINE] [--tolerances 0.3 0.05 0.01 0.002] [--code CHECKOUT]

For each sample program (those whose name does not end in _fails) and tool-tip tolerance
(mm; the tool-axis tolerance stays the machine's): the cycle time in contour and corner mode,
the worst tool-tip error measured on the servo samples over the tolerance, and the wall time of
planning. ``--code`` plans with the fircnc of another checkout (an older commit's worktree, say)
so that two versions can be compared on the same programs; the program files are always this
checkout's samples. Prints a Markdown table and a last row of totals.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-m", "--machine", default="trunnion-ac")
    parser.add_argument("--tolerances", type=float, nargs="+", default=[0.3, 0.05, 0.01, 0.002])
    parser.add_argument("--code", type=Path, default=ROOT, help="checkout whose fircnc plans (default: this one)")
    args = parser.parse_args()
    sys.path.insert(0, str(args.code.resolve()))
    from fircnc.errors import FircncError
    from fircnc.machine import load_machine
    from fircnc.pipeline import interpolate

    machine = load_machine(args.machine)
    from fircnc.gcode_words import written_for
    programs = sorted(p for p in SAMPLES.glob("*.nc") if not p.stem.endswith("_fails")
                      and machine.name in (written_for(p) or [machine.name]))
    modes = ("contour", "corner")
    print(f"fircnc of {args.code.resolve()}; machine {machine.name}; {platform.machine()} {platform.processor()}, "
          f"Python {platform.python_version()}")
    print()
    header = ["program", "tolerance mm"] + [f"{m} s (tip / tol; plan s)" for m in modes]
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    totals = {mode: 0.0 for mode in modes}
    plan_totals = {mode: 0.0 for mode in modes}
    for path in programs:
        for tolerance in args.tolerances:
            cells = []
            for mode in modes:
                t0 = time.perf_counter()
                try:
                    run = interpolate(path, machine, tolerance_mode=mode, position_tolerance=tolerance)
                except FircncError as exc:
                    cells.append(f"error: {exc}")
                    continue
                wall = time.perf_counter() - t0
                cycle = run.result.plan.duration
                totals[mode] += cycle
                plan_totals[mode] += wall
                cells.append(f"{cycle:.3f} ({run.summary.tip_error / tolerance:.2f}; {wall:.2f})")
            print(f"| {path.stem} | {tolerance:g} | " + " | ".join(cells) + " |", flush=True)
    print("| all | | " + " | ".join(f"{totals[m]:.2f} (plan {plan_totals[m]:.1f})" for m in modes) + " |")


if __name__ == "__main__":
    main()
