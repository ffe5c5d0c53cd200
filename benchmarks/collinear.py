"""Cycle and planning time of a 3+2 zigzag written with a point spacing, merged or not.

    python benchmarks/collinear.py [--machine trunnion-ac] [--steps 30 0.5 0.1]

The zigzag of :func:`fircnc.programs.zigzag_3p2` (3 levels of 20 rows of 30 mm at F2000, the
tool 0.5 rad about X) with a waypoint every ``step`` mm along the rows (30: one move per row),
planned with collinear runs merged into one move (the default) and with every waypoint kept
(``merge_collinear=False``, ``--keep-collinear``). Prints a Markdown table: step, moves
programmed, moves planned, cycle s, wall time of planning s (parse, plan and sample in memory).
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fircnc.pipeline import interpolate  # noqa: E402
from fircnc.programs import moves_to_gcode, zigzag_3p2  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--machine", default="trunnion-ac")
    parser.add_argument("--steps", type=float, nargs="+", default=[30.0, 0.5, 0.1])
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp())
    print(f"{platform.machine()}, Python {platform.python_version()}, machine {args.machine}")
    print()
    print("| step mm | moves | merged | moves planned | cycle s | plan s |")
    print("|---|---|---|---|---|---|")
    for step in args.steps:
        tip, axis = zigzag_3p2(step)
        path = folder / f"zigzag-{step:g}.nc"
        path.write_text("\n".join(moves_to_gcode(tip, axis, 2000.0)) + "\n")
        for merge in (True, False):
            start = time.perf_counter()
            interp = interpolate(path, args.machine, merge_collinear=merge)
            wall = time.perf_counter() - start
            print(f"| {step:g} | {len(tip) - 1} | {'yes' if merge else 'no'} | {interp.result.plan.pulse.size} | "
                  f"{interp.result.plan.duration:.4f} | {wall:.2f} |", flush=True)


if __name__ == "__main__":
    main()
