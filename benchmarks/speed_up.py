"""Cycle time of the speed-up trials' rules on a CAM-like raster, on every bundled machine.

    python benchmarks/speed_up.py [--moves 2000]

Plans the wavy raster of ``benchmarks/throughput.py`` (0.5 mm moves, a tilting tool passing
beside the pole, F1800) through the streaming engine twice per machine: as the planner is, and
with the speed-up rule before it (four trials; a trial that put a move out of tolerance that it
did not speed up sent every sped-up move half-way back, see ``fircnc.planner._speed_up``).
Prints cycle times and planning times as a Markdown table.
"""

from __future__ import annotations

import argparse
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _cycle(path: Path, machine) -> tuple[float, float]:
    import fircnc

    t0 = time.perf_counter()
    samples = sum(len(block.t) for block in fircnc.stream(path, machine))
    return samples / machine.controller.servo_rate, time.perf_counter() - t0


def main() -> None:
    import fircnc.planner as planner
    from fircnc.machine import MACHINES_DIR, load_machine
    from fircnc.programs import moves_to_gcode, wavy_raster

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=2000)
    args = parser.parse_args()
    print(f"{args.moves}-move wavy raster; {platform.machine()}, {platform.python_version()}")
    print()
    print("| machine | cycle s | plan s | cycle s, rule before | plan s, rule before | cycle ratio |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "raster.nc"
        tip, axis = wavy_raster(args.moves, step=0.5)
        path.write_text("\n".join(moves_to_gcode(tip, axis, 1800)) + "\n")
        for machine_file in sorted(MACHINES_DIR.glob("*.yaml")):
            machine = load_machine(machine_file)
            now, now_s = _cycle(path, machine)
            rule, tries = planner._nearest_beside, planner.REFINE_TRIES
            planner._nearest_beside = lambda moves, among: np.zeros(len(among), dtype=bool)
            planner.REFINE_TRIES = 4
            try:
                before, before_s = _cycle(path, machine)
            finally:
                planner._nearest_beside, planner.REFINE_TRIES = rule, tries
            print(f"| {machine_file.stem} | {now:.3f} | {now_s:.1f} | {before:.3f} | {before_s:.1f} | "
                  f"{now / before:.3f} |", flush=True)


if __name__ == "__main__":
    main()
