"""Joint peaks of a move from rest to rest in closed form, against brute-force finite differences."""

import numpy as np
import pytest

from fircnc.fir import FirChain, chain_pulse_fraction
from fircnc.kinematics import forward_kinematics, inverse_kinematics
from fircnc.machine import load_machine
from fircnc.move_peaks import PEAK_MARGIN, joint_polynomials, polynomial_peaks

MACHINES = ["trunnion-ac", "head-bc", "nutating-45", "trunnion-bc-offset", "mixed-bc"]


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def random_moves(rng, count, tool_offset=100.0):
    """Moves of 0.05-20 mm with tool axes 0.15-0.6 rad off Z, turning by up to 0.2 rad."""
    start, end = [], []
    for _ in range(count):
        tilt, turn = rng.uniform(0.15, 0.6), rng.uniform(-np.pi, np.pi)
        o0 = unit([np.sin(tilt) * np.cos(turn), np.sin(tilt) * np.sin(turn), np.cos(tilt)])
        o1 = unit(o0 + rng.normal(scale=0.1, size=3))
        p0 = rng.uniform(-20, 20, size=3)
        p1 = p0 + unit(rng.normal(size=3)) * 10 ** rng.uniform(np.log10(0.05), np.log10(20))
        start.append(np.concatenate([p0, p0 + tool_offset * o0]))
        end.append(np.concatenate([p1, p1 + tool_offset * o1]))
    return np.array(start), np.array(end)


def brute_force_ratios(machine, start, end, pulse, delays, rate, start_joints):
    """Worst |v|/V, |a|/A, |j|/J of one move sampled at ``rate`` Hz, by finite differences, on
    the solution branch nearest ``start_joints``."""
    t = np.arange(-3, int((pulse + sum(delays)) * rate) + 5) / rate
    s = chain_pulse_fraction(t, pulse, np.array(delays))
    pq = start + s[:, None] * (end - start)
    axis = pq[:, 3:] - pq[:, :3]
    q = inverse_kinematics(machine, pq[:, :3], axis / np.linalg.norm(axis, axis=1, keepdims=True), start=start_joints)
    limits = machine.limit_table()
    out = []
    for order in (1, 2, 3):
        q = np.diff(q, axis=0) * rate
        out.append((np.abs(q) / limits[:, order - 1]).max())
    return np.array(out)


@pytest.mark.parametrize("own", [False, True], ids=["chain", "own-filters"])
@pytest.mark.parametrize("name", MACHINES)
def test_closed_form_peaks_bound_the_servo_differences_tightly(name, own):
    """The closed form is never below the finite differences at the servo rate (a difference is
    the derivative somewhere in its span) and within the margin plus 1 % of those at 20 kHz (the
    derivative itself); on one chain for all moves, and on each move's own (2-100 ms)."""
    machine = load_machine(name)
    rng = np.random.default_rng(7)
    start, end = random_moves(rng, 12)
    pulse = rng.uniform(0.005, 0.5, size=len(start))
    delays = np.tile([0.1, 0.06], (len(start), 1))
    if own:
        delays = -np.sort(-rng.uniform(0.002, 0.1, size=(len(start), 2)), axis=1)
    poly = joint_polynomials(machine, start, end, 0.001, None)  # near: within bridge_reach(cone) = 6 mrad
    ratios, holds, near, joints = polynomial_peaks(machine, poly, pulse, delays), poly.holds, poly.near, poly.start_joints
    assert holds.sum() >= 6 and not near.any()  # the others turn the tool fast for their length: measured
    for k in np.where(holds)[0]:
        servo = brute_force_ratios(machine, start[k], end[k], pulse[k], delays[k], 1000.0, joints[k])
        fine = brute_force_ratios(machine, start[k], end[k], pulse[k], delays[k], 20000.0, joints[k])
        assert np.all(ratios[k] >= servo * (1 - 1e-9)), (k, ratios[k], servo)
        assert np.all(ratios[k] <= fine * PEAK_MARGIN * 1.01 + 1e-12), (k, ratios[k], fine)
        # the joints returned for the move's start put the tool on its first pose
        tip, axis = forward_kinematics(machine, joints[k:k + 1])
        assert np.allclose(tip[0], start[k, :3], atol=1e-9) and np.allclose(axis[0], unit(start[k, 3:] - start[k, :3]))

def test_a_window_with_one_vertical_tool_axis_takes_its_peaks_in_closed_form():
    """A 3-axis program on an A/C table (the tool vertical throughout, exactly on the pole): nothing
    turns, so nothing is flagged near (the exact-stop plan was sampled whole, 10x the blended
    samples: pocket-vertical.nc planned 0.05 s, arcs-pocket.nc 0.31 s, now 0.02 and 0.08 s), and
    the closed form bounds the servo-rate differences of the inverse kinematics (the free axis
    standing on the pole),
    within the margin of those at 20 kHz. One move tilting the tool and the flag is back."""
    machine = load_machine("trunnion-ac")
    rng = np.random.default_rng(11)
    tips = np.cumsum(rng.uniform(-8, 8, size=(9, 3)), axis=0)
    up = np.array([0.0, 0.0, 100.0])
    start, end = np.hstack([tips[:-1], tips[:-1] + up]), np.hstack([tips[1:], tips[1:] + up])
    poly = joint_polynomials(machine, start, end, 0.015, None)
    assert not poly.near.any() and poly.holds.all()
    pulse = rng.uniform(0.01, 0.5, size=len(start))
    delays = np.tile([0.1, 0.06], (len(start), 1))
    ratios = polynomial_peaks(machine, poly, pulse, delays)
    for k in range(len(start)):
        servo = brute_force_ratios(machine, start[k], end[k], pulse[k], delays[k], 1000.0, poly.start_joints[k])
        fine = brute_force_ratios(machine, start[k], end[k], pulse[k], delays[k], 20000.0, poly.start_joints[k])
        assert np.all(ratios[k] >= servo * (1 - 1e-9)) and np.all(ratios[k] <= fine * PEAK_MARGIN * 1.01 + 1e-12)
    tilted = end.copy()
    tilted[3, 3:] = tilted[3, :3] + 100.0 * unit([0.02, 0.0, 1.0])
    assert joint_polynomials(machine, start, tilted, 0.015, None).near[3]
    # one axis throughout but 4 mrad beside the pole: the samples hold C where the exact solution
    # turns it to the axis's azimuth, so the closed form's q(s) is not theirs: still near
    beside = 100.0 * unit([0.004, 0.0, 1.0])
    start[:, 3:], end[:, 3:] = start[:, :3] + beside, end[:, :3] + beside
    assert joint_polynomials(machine, start, end, 0.015, None).near.all()


def test_moves_near_the_pole_are_left_to_the_measurement():
    """A tool axis through the singularity of an A/C table is flagged, not estimated."""
    machine = load_machine("trunnion-ac")
    offset = 100.0
    o0, o1 = unit([0.05, 0.0, 1.0]), unit([-0.05, 0.01, 1.0])  # passes about 0.01 rad from vertical
    p0, p1 = np.zeros(3), np.array([5.0, 0.0, 0.0])
    start = np.concatenate([p0, p0 + offset * o0])[None]
    end = np.concatenate([p1, p1 + offset * o1])[None]
    poly = joint_polynomials(machine, start, end, 0.02, None)
    ratios = polynomial_peaks(machine, poly, np.array([0.2]), np.array([[0.1, 0.06]]))
    holds, near = poly.holds, poly.near
    assert near[0] and not holds[0] and np.all(ratios[0] == 0)


@pytest.mark.parametrize("miss", [0.0, 0.004])
def test_near_groups_in_sequence_equal_the_whole_exact_stop_plan(tmp_path, miss, monkeypatch):
    """A run of moves near the pole, measured with a neighbour on each side from rest, gives the
    ratios of the whole exact-stop plan sampled in one run (the bridged free axis included)."""
    from conftest import write_program
    from fircnc.gcode import parse_program
    from fircnc.feed_scaling import move_limit_ratios, near_groups, sequence_ratios
    from fircnc.planner import PlanOptions, programmed_pulses, waypoints_pq
    from fircnc.measure import limit_ratio_series
    from fircnc.programs import moves_to_gcode
    from fircnc.trajectory import Plan, active_range, layout, sample

    import fircnc.feed_scaling

    monkeypatch.setattr(fircnc.feed_scaling, "GROUP_SAMPLES", 10**7)  # this whole pass in one group
    machine = load_machine("trunnion-ac")
    n = 21
    tilt = np.linspace(0.05, -0.05, n)
    tip = np.column_stack([np.linspace(0, 20, n), np.zeros(n), np.zeros(n)])
    axis = np.column_stack([np.sin(tilt), np.full(n, np.sin(miss)), np.ones(n)])
    program = parse_program(write_program(tmp_path, "\n".join(moves_to_gcode(tip, axis, 1800, rapid_first=False))),
                            machine)
    options = PlanOptions.for_machine(machine)
    cone = options.cone(np.array([options.orientation_tolerance]))
    way = waypoints_pq(program, options.tool_offset)
    pulse = programmed_pulses(program, machine, way)
    chain = FirChain(options.fir_delays)
    k = len(pulse)
    plan = Plan(way, layout(pulse, np.zeros(k - 1), np.zeros(k), chain.total_delay), pulse, np.zeros(k - 1), chain,
                options.tool_offset, program.move_lines, program.feed)
    whole = sample(plan, machine, options.servo_rate, singular_cone=cone)
    first, stop = active_range(plan, whole.t)
    expected = move_limit_ratios(limit_ratio_series(machine, whole.joints, options.servo_rate), first, stop, k)
    poly = joint_polynomials(machine, way[:-1], way[1:], cone, None)
    groups, long = near_groups(poly.near, plan, options.servo_rate)
    assert not long.any()
    assert groups and all(b - a >= 3 for a, b in groups)
    for a, b in groups:
        ratio, _ = sequence_ratios(plan, a, b, machine, options.servo_rate, cone, poly.start_joints[a])
        np.testing.assert_allclose(ratio, expected[a:b], rtol=1e-6, atol=1e-9)
