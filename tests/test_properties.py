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


@pytest.mark.parametrize("name", sorted(MACHINES))
@settings(max_examples=10, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=programs(), mode=st.sampled_from(["corner", "contour"]), window=st.sampled_from([2, 3, 5, 400]))
def test_random_programs_within_bounds(tmp_path, name, text, mode, window):
    machine = MACHINES[name]
    path = tmp_path / "random.nc"
    path.write_text(text)
    program = parse_program(path, machine)
    options = PlanOptions.for_machine(machine, tolerance_mode=mode, window=window)
    result = plan_program(program, machine, options)
    traj = result.trajectory
    assert_within_bounds(traj, program, machine, options)
    np.testing.assert_allclose(traj.tip[-1], program.tip[-1], atol=1e-9)
    # the windows' samples join into one servo-rate sequence: every tick once, none missing
    np.testing.assert_array_equal(np.rint(traj.t * options.servo_rate), np.arange(len(traj.t)))
