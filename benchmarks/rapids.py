"""Reorienting rapids (G0 in rotary angles) against a lower bound on their time, per bundled machine.

    python benchmarks/rapids.py

Each case is a two-block program: a rapid to the start point X0 Y0 Z50 at given rotary angles,
then one G0 to other angles, the tool tip held (TCP mode, as fircnc reads rotary angles). It is
planned at the machine's defaults; the table gives the chords the move became (see
`fircnc/rotary_chords.py`), fircnc's cycle, and a lower bound on any rest-to-rest motion along
the same joint path: for each joint, the time-optimal jerk-limited (double-S) rest-to-rest time
over its total travel in fircnc's output, at its velocity, acceleration and jerk limits, the
largest over the joints. It bounds any motion along that path: a joint that reverses is at rest
there, so its motion is rest-to-rest pieces, and the optimal times of pieces add up to at least
the optimal time of their whole travel (the optimal motions of the pieces, one after the other,
are one motion over it); and the joints must also move together along the path, which the bound
ignores. Prints a Markdown table; then a second one, of a post's flip of C over a dome's top
(``fircnc.programs.dome_flip_pass``: 0.5 mm steps at F2000, B never negative, through the top and
0.1 mm beside it) on the B/C machines: fircnc's cycle, and with the flip's step left as chords
along its joint path (``POLE_TURN_GAIN`` infinite, as before that rule).
"""

from __future__ import annotations

import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# (machine, start angles, end angles): a tilt with a turn, an unwind at a tilt, a tilt off the pole
CASES = [
    ("trunnion-ac", "A0 C0", "A30 C180"),
    ("trunnion-ac", "A0 C0", "A90 C90"),
    ("trunnion-ac", "A30 C0", "A30 C-90"),
    ("head-bc", "B30 C0", "C360"),
    ("head-bc", "B0 C0", "B45 C90"),
    ("head-bc", "B30 C0", "B-30 C-90"),
    ("nutating-45", "B0 C0", "B90 C45"),
    ("nutating-45", "B60 C0", "C360"),
    ("mixed-bc", "B0 C0", "B45 C90"),
    ("mixed-bc", "B30 C0", "B30 C-90"),
    ("trunnion-bc-offset", "B0 C0", "B60 C120"),
    ("trunnion-bc-offset", "B30 C0", "B-30 C90"),
]


def double_s_time(distance: float, velocity: float, acceleration: float, jerk: float) -> float:
    """Time-optimal rest-to-rest time (s) over ``distance`` within the limits (one unit each).

    With peak velocity u the ramp up lasts u / A + A / J where u >= A^2 / J (else 2 sqrt(u / J))
    and covers, with the ramp down, u times that; a cruise at V covers the rest. (Not
    ``fircnc.fir.rest_to_rest_widths``: its box-chain model takes the jerk peak as L / (w1 w2 w3),
    which holds while the boxes' phases stay apart, so for moves too short to reach the
    acceleration it is up to 6 % under this time, which Ruckig confirms.)"""
    distance = abs(distance)
    if distance == 0.0:
        return 0.0

    def ramp(u: float) -> float:
        return u / acceleration + acceleration / jerk if u * jerk >= acceleration ** 2 else 2.0 * np.sqrt(u / jerk)

    if distance >= velocity * ramp(velocity):
        return distance / velocity + ramp(velocity)
    low, high = 0.0, velocity  # the peak velocity whose ramps cover the distance
    for _ in range(200):
        mid = 0.5 * (low + high)
        low, high = (low, mid) if mid * ramp(mid) > distance else (mid, high)
    return 2.0 * ramp(low)


def one(machine_name: str, start: str, end: str, folder: Path) -> dict:
    from fircnc.machine import load_machine
    from fircnc.pipeline import interpolate

    machine = load_machine(machine_name)
    path = folder / "rapid.nc"
    path.write_text(f"G21 G90\nG0 X0 Y0 Z50 {start}\nG0 {end}\nM30\n")
    t0 = time.perf_counter()
    run = interpolate(path, machine)
    wall = time.perf_counter() - t0
    joints = run.trajectory.joints
    travel = np.abs(np.diff(joints, axis=0)).sum(axis=0)
    limits = machine.limit_table()
    bounds = [double_s_time(travel[i], *limits[i]) for i in range(len(machine.joints))]
    worst = int(np.argmax(bounds))
    joint = machine.joints[worst]
    shown = travel[worst] if joint.kind == "linear" else np.degrees(travel[worst])
    return {"machine": machine_name, "block": f"{start} -> {end}", "chords": run.result.plan.pulse.size,
            "cycle": float(run.trajectory.t[-1] - run.trajectory.t[0]),
            "bound": bounds[worst], "joint": f"{joint.name} {shown:.1f} {'mm' if joint.kind == 'linear' else 'deg'}",
            "wall": wall}


def main() -> None:
    import os

    print(f"{platform.machine()}, Python {platform.python_version()}, {len(os.sched_getaffinity(0))} cores")
    print()
    print("| machine | G0 from -> to | chords | fircnc s | bound s (joint, travel) | fircnc / bound | plan s |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for machine_name, start, end in CASES:
            r = one(machine_name, start, end, Path(tmp))
            print(f"| {r['machine']} | {r['block']} | {r['chords']} | {r['cycle']:.3f} | {r['bound']:.3f} "
                  f"({r['joint']}) | {r['cycle'] / r['bound']:.2f} | {r['wall']:.2f} |", flush=True)
        dome_flips(Path(tmp))


def dome_flips(folder: Path) -> None:
    import math

    import fircnc.rotary_chords as rotary_chords
    from fircnc.pipeline import interpolate
    from fircnc.programs import dome_flip_pass

    print()
    print("| machine | dome pass | fircnc s | chords along the joint path s | plan s |")
    print("|---|---|---|---|---|")
    for machine_name in ("head-bc", "nutating-45", "mixed-bc", "trunnion-bc-offset"):
        for shift, where in ((0.0, "through the top"), (0.1, "0.1 mm beside it")):
            path = folder / "dome.nc"
            path.write_text("\n".join(dome_flip_pass(2000.0, shift)) + "\n")
            t0 = time.perf_counter()
            cycle = interpolate(path, machine_name).trajectory.t[-1]
            wall = time.perf_counter() - t0
            gain, rotary_chords.POLE_TURN_GAIN = rotary_chords.POLE_TURN_GAIN, math.inf
            try:
                chorded = interpolate(path, machine_name).trajectory.t[-1]
            finally:
                rotary_chords.POLE_TURN_GAIN = gain
            print(f"| {machine_name} | {where} | {cycle:.3f} | {chorded:.3f} | {wall:.2f} |", flush=True)


if __name__ == "__main__":
    main()
