"""Wall time of each writer on a synthetic smooth trajectory of N servo samples.

    python benchmarks/writers.py [N ...]        (default 100000)

Prints a Markdown table: writer, samples, seconds, samples per second. Each writer first writes
a 1,000-sample trajectory (its libraries' imports are a one-off per process, not a per-sample
cost), then the best of ``REPEATS`` timed writes is printed (other work on the machine only
slows a run down).
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fircnc.kinematics import forward_kinematics  # noqa: E402
from fircnc.machine import load_machine  # noqa: E402
from fircnc.trajectory import Trajectory  # noqa: E402
from fircnc.writers import write_trajectory  # noqa: E402


REPEATS = 3


def _trajectory(machine, n: int) -> Trajectory:
    t = np.arange(n) / 1000.0
    q = np.column_stack([np.sin(t * f) for f in (0.1, 0.2, 0.3, 0.01, 0.05)])
    tip, axis = forward_kinematics(machine, q)
    return Trajectory(t, tip, axis, q, machine.joint_names, 1000.0)


def main() -> None:
    sizes = [int(a) for a in sys.argv[1:]] or [100_000]
    machine = load_machine("trunnion-ac")
    folder = Path(tempfile.mkdtemp())
    print(f"{platform.machine()}, Python {platform.python_version()}")
    print()
    print("| writer | samples | s | samples/s |")
    print("|---|---|---|---|")
    warm = _trajectory(machine, 1000)
    for suffix in ("csv", "rrd", "mcap"):
        write_trajectory(warm, machine, folder / f"warm.{suffix}", programmed_tip=warm.tip[::100])
    for n in sizes:
        traj = _trajectory(machine, n)
        for suffix in ("csv", "rrd", "mcap"):
            walls = []
            for _ in range(REPEATS):
                start = time.perf_counter()
                write_trajectory(traj, machine, folder / f"out.{suffix}", programmed_tip=traj.tip[::100])
                walls.append(time.perf_counter() - start)
            wall = min(walls)
            print(f"| {suffix} | {n} | {wall:.2f} | {n / wall:,.0f} |")


if __name__ == "__main__":
    main()
