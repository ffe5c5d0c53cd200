"""Property-based: random programs on every bundled machine stay within tolerances (tool tip
and tool axis) and joint limits, measured by the brute-force checkers of the tests (not the
planner's own error functions)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import MACHINE_FILES, assert_within_bounds
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.engine import plan_program
from fircnc.planner import PlanOptions

MACHINES = {p.stem: load_machine(p) for p in MACHINE_FILES}


@st.composite
def programs(draw):
    moves = draw(st.integers(2, 9))
    lengths = [draw(st.floats(0.01, 50.0)) for _ in range(moves)]
    turns = [draw(st.floats(0.0, np.pi)) for _ in range(moves)]  # up to full reversals
    heading, tip, rows = 0.0, np.zeros(3), []
    for length, turn in zip(lengths, turns):
        heading += turn * draw(st.sampled_from([-1, 1]))
        climb = draw(st.floats(-0.3, 0.3))
        tip = tip + length * np.array([np.cos(heading), np.sin(heading), climb])
        # exactly at the singularity (vertical tool) or at least 5 mrad clear of it: near misses
        # outside the bridged cone still slow the feed a lot (issue 4), and make examples slow
        tilt = draw(st.one_of(st.just(0.0), st.floats(0.005, 0.4)))
        azimuth = draw(st.floats(-np.pi, np.pi))
        rows.append((tip.copy(), [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)]))
    feed = draw(st.sampled_from([300, 1200, 3000]))
    lines = ["G21 G90 G94", f"G1 X0 Y0 Z0 I0 J0 K1 F{feed}"]
    lines += [f"X{p[0]:.4f} Y{p[1]:.4f} Z{p[2]:.4f} I{o[0]:.6f} J{o[1]:.6f} K{o[2]:.6f}" for p, o in rows]
    return "\n".join(lines) + "\n"


def _planned(tmp_path, name: str, text: str, **options):
    """The program ``text`` parsed and planned on the bundled machine ``name`` with ``options``."""
    machine = MACHINES[name]
    path = tmp_path / "random.nc"
    path.write_text(text)
    program = parse_program(path, machine)
    opts = PlanOptions.for_machine(machine, **options)
    return program, machine, opts, plan_program(program, machine, opts)


@pytest.mark.parametrize("name", sorted(MACHINES))
@settings(max_examples=10, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=programs(), mode=st.sampled_from(["corner", "contour"]), window=st.sampled_from([2, 3, 5, 400]))
def test_random_programs_within_bounds(tmp_path, name, text, mode, window):
    program, machine, options, result = _planned(tmp_path, name, text, tolerance_mode=mode, window=window)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    np.testing.assert_allclose(traj.tip[-1], program.tip[-1], atol=1e-9)
    # the windows' samples join into one servo-rate sequence: every tick once, none missing
    np.testing.assert_array_equal(np.rint(traj.t * options.servo_rate), np.arange(len(traj.t)))


@st.composite
def point_spaced_programs(draw):
    """Straight runs of 1-20 mm cut into moves of 0.05-1 mm (a CAM point spacing), printed to
    0.1 um, at random corners, with one tool axis (vertical or tilted up to 0.4 rad) per run."""
    heading, tip, rows = 0.0, np.zeros(3), []
    for _ in range(draw(st.integers(2, 5))):
        heading += draw(st.floats(0.0, np.pi)) * draw(st.sampled_from([-1, 1]))
        climb = draw(st.floats(-0.3, 0.3))
        direction = np.array([np.cos(heading), np.sin(heading), climb])
        length, spacing = draw(st.floats(1.0, 20.0)), draw(st.floats(0.05, 1.0))
        tilt = draw(st.one_of(st.just(0.0), st.floats(0.005, 0.4)))
        azimuth = draw(st.floats(-np.pi, np.pi))
        axis = [np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), np.cos(tilt)]
        pieces = max(int(length / spacing), 1)
        rows += [(tip + length * k / pieces * direction, axis) for k in range(1, pieces + 1)]
        tip = tip + length * direction
    lines = ["G21 G90 G94", f"G1 X0 Y0 Z0 I0 J0 K1 F{draw(st.sampled_from([600, 3000]))}"]
    lines += [f"X{p[0]:.4f} Y{p[1]:.4f} Z{p[2]:.4f} I{o[0]:.6f} J{o[1]:.6f} K{o[2]:.6f}" for p, o in rows]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("name", sorted(MACHINES))
@settings(max_examples=4, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=point_spaced_programs(), tolerance=st.sampled_from([0.3, 0.01]))
def test_point_spaced_programs_merged_stay_within_bounds_of_the_program_as_written(tmp_path, name, text, tolerance):
    """Collinear runs are merged (fircnc.collinear): measured against every waypoint as written."""
    program, machine, options, result = _planned(tmp_path, name, text, position_tolerance=tolerance)
    assert result.plan.pulse.size < program.move_count or program.move_count <= 5
    assert_within_bounds(result.trajectory, program, machine, options)


@st.composite
def programs_in_angles(draw, machine):
    """A posted program in rotary angles for ``machine``: CAM steps (tip 0.05-3 mm, each angle by
    up to 8 deg), index moves between retracts (each angle by up to 120 deg) and unwinds (an
    axis by a whole turn, where its range allows), every angle 5 deg inside a limited range."""
    idx = [i for i, j in enumerate(machine.joints) if j.is_rotary]
    low, high = machine.ranges()
    lo = [np.degrees(low[i]) + 5 if np.isfinite(low[i]) else -400.0 for i in idx]
    hi = [np.degrees(high[i]) - 5 if np.isfinite(high[i]) else 400.0 for i in idx]
    names = [machine.joints[i].name for i in idx]

    def words(angles):
        return " ".join(f"{n}{a:.3f}" for n, a in zip(names, angles))

    angles = [draw(st.floats(max(l, -30.0), min(h, 30.0))) for l, h in zip(lo, hi)]
    tip = np.array([0.0, 0.0, 5.0])
    lines = ["G21 G90 G94", f"G0 X0 Y0 Z5 {words(angles)}", f"G1 Z0 F{draw(st.sampled_from([600, 1500, 3000]))}"]
    for _ in range(draw(st.integers(2, 6))):
        kind = draw(st.sampled_from(["step", "step", "index", "unwind"]))
        if kind == "step":
            tip = tip + np.array([draw(st.floats(-3, 3)), draw(st.floats(-3, 3)), draw(st.floats(-0.5, 0.5))])
            angles = [float(np.clip(a + draw(st.floats(-8, 8)), l, h)) for a, l, h in zip(angles, lo, hi)]
            lines.append(f"G1 X{tip[0]:.4f} Y{tip[1]:.4f} Z{tip[2]:.4f} {words(angles)}")
        elif kind == "index":
            angles = [float(np.clip(a + draw(st.floats(-120, 120)), l, h)) for a, l, h in zip(angles, lo, hi)]
            lines += [f"G0 Z{tip[2] + 20:.4f}", f"G0 {words(angles)}", f"G1 Z{tip[2]:.4f}"]
        else:
            k = draw(st.integers(0, len(angles) - 1))
            turn = 360.0 if angles[k] + 360.0 <= hi[k] else -360.0
            if lo[k] <= angles[k] + turn <= hi[k]:
                angles[k] += turn
                lines += [f"G0 Z{tip[2] + 20:.4f}", f"G0 {words(angles)}", f"G1 Z{tip[2]:.4f}"]
    return "\n".join(lines) + "\nM30\n"


@pytest.mark.parametrize("name", sorted(MACHINES))
@settings(max_examples=5, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data(), mode=st.sampled_from(["corner", "contour"]), window=st.sampled_from([3, 400]))
def test_random_programs_in_rotary_angles_within_bounds(tmp_path, name, data, mode, window):
    """Moves in rotary angles follow their joint path (chords): every sample within bounds of
    the program as parsed, the motion ending on the last waypoint and starting at the programmed
    angles (winds, unwinds and index moves after it included), unless the start is within 0.1 rad
    of a singularity, where the free axis is bridged (see the README's Kinematics)."""
    from fircnc.kinematics import forward_kinematics, rotary_solutions

    text = data.draw(programs_in_angles(MACHINES[name]))
    program, machine, options, result = _planned(tmp_path, name, text, tolerance_mode=mode, window=window)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    np.testing.assert_allclose(traj.tip[-1], program.tip[-1], atol=1e-9)
    start_axis = forward_kinematics(machine, program.start_joints[None])[1]
    if not rotary_solutions(machine, start_axis, 0.1)[1].any():
        rotary = machine.rotary_mask
        np.testing.assert_allclose(traj.joints[0, rotary], program.start_joints[rotary], atol=1e-9)
