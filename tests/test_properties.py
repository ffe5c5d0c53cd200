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
