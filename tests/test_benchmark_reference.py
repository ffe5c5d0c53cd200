"""The benchmark's Ruckig reference at equal tolerances (benchmarks/cycle_time.py): the pieces it
cuts each move into keep the tool on the programmed line, and are the fewest that do."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from fircnc.kinematics import forward_kinematics, inverse_kinematics
from fircnc.machine import load_machine
from fircnc.pipeline import interpolate

from conftest import ROOT, SAMPLES

spec = importlib.util.spec_from_file_location("cycle_time", ROOT / "benchmarks" / "cycle_time.py")
cycle_time = importlib.util.module_from_spec(spec)
spec.loader.exec_module(cycle_time)


def line_errors(machine, a, b, tip0, tip1, axis0, axis1, points=401):
    """Brute force: tip distance to segment tip0-tip1 and axis angle to the programmed axis at
    the nearest point, along the joint-space line a-b."""
    u = np.linspace(0.0, 1.0, points)[:, None]
    tip, axis = forward_kinematics(machine, (1 - u) * a + u * b)
    d = tip1 - tip0
    s = np.clip((tip - tip0) @ d / max(d @ d, 1e-300), 0.0, 1.0) if d @ d > 0 else np.zeros(points)
    distance = np.linalg.norm(tip - (tip0 + s[:, None] * d), axis=1)
    programmed = axis0 + s[:, None] * (axis1 - axis0)  # Q - P with Q = P + O linear
    cos = np.sum(axis * programmed, axis=1) / np.linalg.norm(axis, axis=1) / np.linalg.norm(programmed, axis=1)
    return distance.max(), np.arccos(np.clip(cos, -1.0, 1.0)).max()


@pytest.mark.parametrize("name", ["paper-table1.nc", "zigzag-reversals.nc"])
def test_pieces_stay_on_the_line_and_are_fewest(name):
    machine = load_machine("trunnion-ac")
    interp = interpolate(SAMPLES / name, machine)
    program, options = interp.program, interp.options
    pos = np.full(program.move_count, options.position_tolerance)
    ori = np.full(program.move_count, options.orientation_tolerance)
    pieces, _, _ = cycle_time.tolerance_pieces(machine, program, pos, ori, cone=0.0)
    ends = inverse_kinematics(machine, program.tip, program.axis)
    assert len(pieces) > program.move_count  # the tool axis turns: one line per move strays
    starts = np.array([a for a, _, _ in pieces])
    stops = np.array([b for _, b, _ in pieces])
    np.testing.assert_allclose(starts[1:], stops[:-1])  # one continuous joint path
    np.testing.assert_allclose(starts[0], ends[0], atol=1e-9)
    np.testing.assert_allclose(stops[-1], ends[-1], atol=1e-9)
    # pieces follow in program order: a piece ending on a move's end point closes that move
    k = 0
    for index, (a, b, _) in enumerate(pieces):
        line = (program.tip[k], program.tip[k + 1], program.axis[k], program.axis[k + 1])
        tip_err, axis_err = line_errors(machine, a, b, *line)
        assert tip_err <= 1.01 * pos[k] and axis_err <= 1.01 * ori[k]  # 21 checked points of 401
        at_move_end = np.linalg.norm(forward_kinematics(machine, b[None])[0][0] - program.tip[k + 1]) < 1e-9
        if not at_move_end:
            # fewest: the line one grid step (1/64 of the move) further strays from the line
            tip0, tip1, axis0, axis1 = line
            s = np.linalg.norm(forward_kinematics(machine, b[None])[0][0] - tip0) / np.linalg.norm(tip1 - tip0)
            further = min(s + 1.0 / 64, 1.0)
            tip, axis = tip0 + further * (tip1 - tip0), axis0 + further * (axis1 - axis0)
            c = inverse_kinematics(machine, tip[None], (axis / np.linalg.norm(axis))[None], start=b)[0]
            tip_err, axis_err = line_errors(machine, a, c, *line)
            assert tip_err > pos[k] or axis_err > ori[k]
        k += at_move_end
    assert k == program.move_count


def test_pieces_of_a_turn_in_place_follow_its_arc(tmp_path):
    """A G53.1 turn in place (the tool tip still, the axis turning 30 deg) measured its pieces
    against the start axis alone (0.91 rad 'left' on tilted-plane-3p2.nc): each piece now keeps
    the axis within the tolerance of the arc it turns on, checked against the arc sampled
    finely, and the turn takes more than one piece."""
    from fircnc.gcode import parse_program

    path = tmp_path / "turn.nc"
    path.write_text("G0 X0 Y0 Z50 I0 J0 K1\nG1 X0 Y0 Z50 I0 J-0.5 K0.8660254 F1000\nG1 X5\n")
    machine = load_machine("trunnion-ac")
    program = parse_program(path, machine)
    tolerance = 0.01
    pos, ori = np.full(program.move_count, 0.3), np.full(program.move_count, tolerance)
    pieces, _, worst_axis = cycle_time.tolerance_pieces(machine, program, pos, ori, cone=0.0)
    arc = np.linspace(0.0, 1.0, 2001)[:, None]
    a0, a1 = program.axis[0], program.axis[1]
    omega = np.arccos(a0 @ a1)
    on_arc = (np.sin((1 - arc) * omega) * a0 + np.sin(arc * omega) * a1) / np.sin(omega)  # slerp
    turn = [(a, b) for a, b, _ in pieces if np.linalg.norm(forward_kinematics(machine, b[None])[0][0]
                                                           - program.tip[0]) < 1e-6]
    assert len(turn) > 1
    for a, b in turn:
        u = np.linspace(0.0, 1.0, 101)[:, None]
        _, axis = forward_kinematics(machine, (1 - u) * a + u * b)
        nearest = np.arccos(np.clip(axis @ on_arc.T, -1.0, 1.0)).min(axis=1)
        assert nearest.max() <= 1.02 * tolerance
    assert worst_axis <= 1.02 * tolerance


def test_the_posted_benchmark_programs_read_on_their_machines_as_drawn(tmp_path):
    """benchmarks/posted.py: each seed's program is the same text every time, reads on its
    machine file (benchmarks/machines/) without an error, and has the blocks it was drawn with:
    a canned cycle's holes, a 3+2 plane, rapids; seeds differ."""
    from fircnc.gcode import parse_program

    spec = importlib.util.spec_from_file_location("posted", ROOT / "benchmarks" / "posted.py")
    posted = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(posted)
    texts = [posted.posted_program(seed) for seed in range(8)]
    assert texts == [posted.posted_program(seed) for seed in range(8)]
    assert len(set(texts)) == 8
    joined = "".join(texts)
    assert "G68.2" in joined and "G53.1" in joined and any(f"G{c} " in joined for c in (81, 82, 83, 73, 85, 89))
    for seed, text in enumerate(texts):
        machine = load_machine(ROOT / "benchmarks" / "machines" / f"{posted.MACHINES[seed % 4]}.yaml")
        path = tmp_path / f"posted-{seed}.nc"
        path.write_text(text)
        program = parse_program(path, machine)
        assert program.move_count >= 20
        assert program.rapid.any() and (~program.rapid).any()


def test_the_rapids_bound_is_the_time_optimal_rest_to_rest_time():
    """benchmarks/rapids.py's bound per joint, the double-S rest-to-rest time, against Ruckig's
    time-optimal one-joint trajectory (with and without a cruise, a ramp without reaching the
    acceleration limit); and subadditive in the distance (what makes it a bound over a reversal)."""
    ruckig = pytest.importorskip("ruckig")
    spec = importlib.util.spec_from_file_location("rapids", ROOT / "benchmarks" / "rapids.py")
    rapids = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rapids)
    for distance, v, a, j in [(360.0, 180.0, 1500.0, 30000.0), (5.0, 180.0, 1500.0, 30000.0),
                              (0.01, 180.0, 1500.0, 30000.0), (100.0, 30.0, 500.0, 10000.0), (2.0, 200.0, 3000.0, 1000.0)]:
        otg = ruckig.Ruckig(1)
        inp = ruckig.InputParameter(1)
        inp.current_position, inp.target_position = [0.0], [distance]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v], [a], [j]
        out = ruckig.Trajectory(1)
        assert otg.calculate(inp, out) == ruckig.Result.Working
        assert rapids.double_s_time(distance, v, a, j) == pytest.approx(out.duration, rel=1e-6)
    d = np.linspace(0.0, 100.0, 201)
    t = np.array([rapids.double_s_time(x, 180.0, 1500.0, 30000.0) for x in d])
    pieces = t[:, None] + t[None, :]  # f(a) + f(b) against f(a + b), for every a + b on the grid
    whole = np.array([[t[i + k] if i + k < len(d) else np.inf for k in range(len(d))] for i in range(len(d))])
    assert (pieces >= np.where(np.isfinite(whole), whole, -np.inf) - 1e-12).all() and (np.diff(t) > 0).all()
