"""Forward/inverse kinematics on every bundled machine: round trips, continuity, singularity."""

from pathlib import Path

import numpy as np
import pytest

from conftest import MACHINE_FILES, fd_ratios
from fircnc.kinematics import (UnreachableError, _rotate, forward_kinematics, inverse_kinematics, jump_from_history,
                               linear_solve)
from fircnc.machine import load_machine


def random_joints(machine, rng, count):
    low, high = machine.ranges()
    low = np.where(np.isfinite(low), low, -2 * np.pi)
    high = np.where(np.isfinite(high), high, 2 * np.pi)
    return rng.uniform(low * 0.5, high * 0.5, size=(count, len(machine.joints)))


@pytest.mark.parametrize("path", MACHINE_FILES, ids=lambda p: p.stem)
def test_fk_ik_round_trip_on_random_poses(path):
    machine = load_machine(path)
    rng = np.random.default_rng(7)
    q = random_joints(machine, rng, 300)
    tip, axis = forward_kinematics(machine, q)
    for i in range(len(q)):  # each pose alone: IK must give a pose-equal solution in range
        sol = inverse_kinematics(machine, tip[i:i + 1], axis[i:i + 1])
        t2, a2 = forward_kinematics(machine, sol)
        np.testing.assert_allclose(t2, tip[i:i + 1], atol=1e-9)
        np.testing.assert_allclose(a2, axis[i:i + 1], atol=1e-12)
        low, high = machine.ranges()
        assert np.all(sol >= low - 1e-9) and np.all(sol <= high + 1e-9)


@pytest.mark.parametrize("path", MACHINE_FILES, ids=lambda p: p.stem)
def test_ik_follows_a_continuous_joint_motion(path):
    machine = load_machine(path)
    rng = np.random.default_rng(11)
    a, b = random_joints(machine, rng, 2)
    s = np.linspace(0, 1, 2000)[:, None]
    q = a + s * (b - a)
    tip, axis = forward_kinematics(machine, q)
    sol = inverse_kinematics(machine, tip, axis)
    t2, a2 = forward_kinematics(machine, sol)
    np.testing.assert_allclose(t2, tip, atol=1e-8)
    np.testing.assert_allclose(a2, axis, atol=1e-11)
    step = np.abs(np.diff(sol, axis=0)).max(axis=0)
    assert step.max() < 5 * np.abs(np.diff(q, axis=0)).max() + 1e-9  # no jump between samples


@pytest.mark.parametrize("axis", [[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
def test_vector_rotation_is_rodrigues_right_handed(axis):
    u = np.array(axis)
    rng = np.random.default_rng(3)
    angle, v = rng.uniform(-4, 4, 50), rng.normal(size=(50, 3))
    k = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    matrices = np.eye(3) + np.sin(angle)[:, None, None] * k + (1 - np.cos(angle))[:, None, None] * (k @ k)
    expected = np.einsum("nij,nj->ni", matrices, v)
    np.testing.assert_allclose(_rotate(u, np.cos(angle), np.sin(angle), v), expected, atol=1e-12)
    # a quarter turn about +z takes x to y (right-handed); one (3,) vector for all rows works too
    quarter = _rotate(np.array([0.0, 0.0, 1.0]), np.array([0.0]), np.array([1.0]), np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(quarter[0], [0.0, 1.0, 0.0], atol=1e-15)


def test_table_rotation_moves_the_tip_in_machine_coordinates():
    m = load_machine("trunnion-ac")
    # C = 90 deg turns the workpiece: a tip at workpiece (10, 0, 0) must sit at machine (0, 10, 0)
    q = np.array([[0.0, 10.0, 0.0, 0.0, np.pi / 2]])
    tip, axis = forward_kinematics(m, q)
    np.testing.assert_allclose(tip[0], [10.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(axis[0], [0.0, 0.0, 1.0], atol=1e-15)


def test_singularity_holds_the_free_axis():
    m = load_machine("trunnion-ac")
    # tool axis swept through the vertical in the Y-Z plane: A goes through 0, C must not spin
    angle = np.linspace(-0.3, 0.3, 601)
    axis = np.column_stack([np.zeros_like(angle), np.sin(angle), np.cos(angle)])
    tip = np.zeros_like(axis)
    q = inverse_kinematics(m, tip, axis)
    c = q[:, m.index("C")]
    assert np.ptp(c) < 1e-9
    a = q[:, m.index("A")]
    assert np.all(np.abs(np.diff(a)) < 2e-3)
    # and a tool that stays vertical keeps C where it starts
    q = inverse_kinematics(m, np.zeros((50, 3)), np.tile([0, 0, 1.0], (50, 1)))
    assert np.all(q[:, m.index("C")] == 0.0)


def test_endless_axis_winds_without_jumps():
    m = load_machine("trunnion-ac")
    turn = np.linspace(0, 6 * np.pi, 3000)  # three full turns of the tool azimuth
    tilt = 0.3
    axis = np.column_stack([np.sin(tilt) * np.cos(turn), np.sin(tilt) * np.sin(turn), np.full_like(turn, np.cos(tilt))])
    q = inverse_kinematics(m, np.zeros_like(axis), axis)
    c = q[:, m.index("C")]
    assert np.abs(np.diff(c)).max() < 0.01
    assert np.ptp(c) == pytest.approx(6 * np.pi, rel=1e-6)


def test_limited_axis_stays_in_range():
    m = load_machine("head-bc")  # C limited to +-360 deg
    turn = np.linspace(0, 1.8 * np.pi, 500)
    axis = np.column_stack([0.3 * np.cos(turn), 0.3 * np.sin(turn), np.full_like(turn, np.sqrt(1 - 0.09))])
    q = inverse_kinematics(m, np.zeros_like(axis), axis)
    low, high = m.ranges()
    assert np.all(q >= low - 1e-9) and np.all(q <= high + 1e-9)


def test_unreachable_axis_is_an_error():
    m = load_machine("nutating-45")  # tilts 0..90 deg only
    with pytest.raises(UnreachableError) as info:
        inverse_kinematics(m, np.zeros((3, 3)), np.array([[0, 0, 1.0], [0, 0.5, 0.8], [0, 0, -1.0]]))
    assert info.value.index == 2


def test_cross_rows_is_the_cross_product():
    from fircnc.rows import cross_rows

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_allclose(cross_rows(a, b), np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(cross_rows(a, b[0]), np.cross(a, b[0]), atol=1e-15)
    np.testing.assert_allclose(cross_rows(a[0], b), np.cross(a[0], b), atol=1e-15)


def _bridged_within_its_ends(values: np.ndarray, a: int, b: int) -> np.ndarray:
    """``values`` with the run [a, b) bridged; asserts the samples outside it kept and the
    bridge within BRIDGE_TURN of its two ends."""
    from fircnc.kinematics import BRIDGE_TURN, _bridge

    mask = np.zeros(len(values), dtype=bool)
    mask[a:b] = True
    out = _bridge(values, mask)
    np.testing.assert_array_equal(out[~mask], values[~mask])
    low, high = min(out[a - 1], out[b]), max(out[a - 1], out[b])
    assert out[a:b].min() >= low - BRIDGE_TURN - 1e-9 and out[a:b].max() <= high + BRIDGE_TURN + 1e-9
    return out


@pytest.mark.parametrize("speed", [0.001, 0.02])
def test_a_bridge_continues_the_motion_without_winding_the_free_axis(speed):
    """A free axis bridged across a run of 7,000 samples, leaving it at ``speed`` rad per sample
    (0.02: about the C of an A/C table just outside the cone where the tool axis passes 0.45
    degrees from the pole). One quintic matching that speed over the whole run wound C by 43
    turns (found by the property test); the bridge stays within BRIDGE_TURN of its two ends,
    has no jump of speed at its edges, and its acceleration is that of coming to rest within
    BRIDGE_TURN (at most 2 speed^2 / BRIDGE_TURN per sample^2, the quintic's peak included)."""
    from fircnc.kinematics import BRIDGE_TURN

    n, a, b = 9000, 1000, 8000
    values = np.zeros(n)
    values[:a] = 0.2 + 1e-4 * np.arange(a) - 1e-7 * np.arange(a) ** 2  # slowing into the run
    values[b:] = 2.0 + speed * np.arange(n - b)  # fast out of it
    out = _bridged_within_its_ends(values, a, b)
    v, acc = np.diff(out), np.diff(out, 2)
    peak = max(2.0 * speed ** 2 / BRIDGE_TURN, 2e-7)
    assert np.abs(acc).max() <= peak
    for edge in (a - 1, b - 1):  # the first differences on both sides of each edge
        assert abs(v[edge] - v[edge - 1]) <= peak


def test_a_long_bridge_does_not_carry_an_edge_acceleration_across_the_run():
    """A free axis entering a run of 98,000 samples (a tool axis at rest on the pole for 98 s
    between slow exact stops) just after starting from rest, accelerating at 1e-7 rad per
    sample^2. The quintic that continues value, speed and acceleration over the whole run
    carries a0 h^2 = 960 rad into it (16 rad at its peak): on a random trunnion-ac program C
    swung 380 deg while the tool stood on the pole and the feed scaling slowed the move 10^6 x without effect. The bridge stays within
    BRIDGE_TURN of its two ends and continues the motion at its edges."""
    n, a, b = 100_000, 1000, 99_000
    values = np.full(n, 0.5)
    values[:a] = 0.2 + 0.5e-7 * np.maximum(np.arange(a) - (a - 30), 0.0) ** 2
    v = np.diff(_bridged_within_its_ends(values, a, b))
    for edge in (a - 1, b - 1):  # no jump of speed: the change of the first difference is the acceleration's
        assert abs(v[edge] - v[edge - 1]) <= 2e-7


@pytest.mark.parametrize("miss", [0.008, 0.012, 0.02, 0.03])
def test_a_pass_beside_the_pole_is_bridged_along_the_path_within_the_cone(miss):
    """A/C table, the tool axis sweeping past the vertical ``miss`` rad beside it, uniformly in
    time, cone 0.015 rad. Inside the cone the exact C turns about 165 deg; bridged along the path
    onto the other solution it turns under 40 deg while A tilts through zero. Just outside (up to
    three cones) C turns as far as the exact solution but never faster. Everywhere the tool axis
    the joints give (forward kinematics) is within the cone of the wanted one, without jumps."""
    machine = load_machine("trunnion-ac")
    cone, n = 0.015, 2000
    i = np.linspace(0.09, -0.09, n)
    axis = np.column_stack([i, np.full(n, miss), np.sqrt(1 - i**2 - miss**2)])
    tip = np.column_stack([np.linspace(4, 16, n), np.full(n, 24.0), np.zeros(n)])
    c, a = machine.joint_names.index("C"), machine.joint_names.index("A")
    q = inverse_kinematics(machine, tip, axis, singular_cone=cone)
    exact = inverse_kinematics(machine, tip, axis)
    got_tip, got_axis = forward_kinematics(machine, q)
    np.testing.assert_allclose(got_tip, tip, atol=1e-9)
    assert np.arccos(np.clip(np.sum(got_axis * axis, axis=1), -1, 1)).max() <= cone + 1e-9
    turn, exact_turn = np.ptp(q[:, c]), np.ptp(exact[:, c])
    assert np.degrees(exact_turn) > 140
    if miss < cone:
        assert np.degrees(turn) < 40 and np.sign(q[0, a]) != np.sign(q[-1, a])
    else:
        assert np.abs(np.diff(q[:, c])).max() <= np.abs(np.diff(exact[:, c])).max() + 1e-12
    assert np.abs(np.diff(q[:, [a, c]], axis=0)).max() < 0.01  # no jump between samples


def test_quintic_hermite_meets_its_end_conditions():
    """_hermite5 (the bridges' quintic): value, first and second derivative at both ends are
    the ones asked for (derivatives by central differences of the polynomial)."""
    from fircnc.kinematics import _hermite5

    rng = np.random.default_rng(5)
    h = 1e-4
    for _ in range(5):
        y0, d0, c0, y1, d1, c1 = rng.normal(size=6) * [3, 1, 1, 3, 1, 1]
        f = lambda s: _hermite5(np.atleast_1d(s), y0, d0, c0, y1, d1, c1)[0]  # noqa: E731
        for s, y, d, c in ((0.0, y0, d0, c0), (1.0, y1, d1, c1)):
            assert abs(f(s) - y) < 1e-12
            assert abs((f(s + h) - f(s - h)) / (2 * h) - d) < 1e-6
            assert abs((f(s + h) - 2 * f(s) + f(s - h)) / h**2 - c) < 1e-4


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_a_history_near_a_fold_is_continued_on_its_own_solution(side):
    """Near nutating-45's fold (B180, the tool at its widest tilt) the two solutions lie 10 deg
    apart in B, well within the jump the IK tolerates after a history. The solution that
    continues the history must win over the other, whichever label it has; before, the first
    label won the tie, and a window seam jumped B by 10 deg in a tick ("cannot continue")."""
    m = load_machine("nutating-45")
    b, c = m.index("B"), m.index("C")
    s = np.linspace(0.0, 1.0, 50)[:, None]
    q = np.zeros((50, len(m.joints)))
    q[:, b] = np.radians(180.0 + side * (5.0 + 2.0 * s[:, 0]))  # B 185 -> 187 or 175 -> 173
    q[:, c] = np.radians(40.0 + 10.0 * s[:, 0])
    tip, axis = forward_kinematics(m, q)
    sol = inverse_kinematics(m, tip, axis, history=q[:3])
    np.testing.assert_allclose(sol[:, [b, c]], q[:, [b, c]], atol=1e-7)  # the programmed path, no jump


def test_a_pass_through_the_pole_swings_the_free_axis_round_where_crossing_would_leave_a_range():
    """trunnion-ac (A -30..120 deg): the tool axis tilts from 35 deg on one side through the
    vertical to 35 deg on the other. Crossing over (A through 0, C held) starts or ends at A -35;
    only the free axis C swinging round by 180 deg at the pole keeps A in range. Before, both
    labellings crossed over (A from -35 deg). The swing is bridged within twice the cone of the
    programmed axis, smoothly (no step of C over 2 deg between samples)."""
    m = load_machine("trunnion-ac")
    tilt = np.radians(np.linspace(-35.0, 35.0, 3000))
    axis = np.column_stack([np.sin(tilt), np.zeros_like(tilt), np.cos(tilt)])
    cone = 0.015
    q = inverse_kinematics(m, np.zeros_like(axis), axis, singular_cone=cone)
    low, high = m.ranges()
    assert ((q >= low - 1e-9) & (q <= high + 1e-9)).all()
    _, reached = forward_kinematics(m, q)
    assert np.arccos(np.clip((reached * axis).sum(axis=1), -1.0, 1.0)).max() <= 2.0 * cone
    assert np.degrees(np.abs(np.diff(q[:, m.index("C")]))).max() < 2.0
    assert np.degrees(np.ptp(q[:, m.index("C")])) == pytest.approx(180.0, abs=1.0)


def test_a_program_passing_the_pole_keeps_the_solution_its_later_tilt_needs():
    """A random CAM-like program (fuzz, 665 moves on trunnion-ac, corner mode): the tool passes
    0.8 deg beside the vertical (the blend takes it over the pole) and later tilts 39 deg on A's
    positive side. The bridge crossed to the other solution at the pass, and A went to -38.75 deg,
    past its -30 deg end, on every labelling: a range error. It now swings C round there."""
    from fircnc.engine import plan_program
    from fircnc.gcode import parse_program
    from fircnc.planner import PlanOptions

    machine = load_machine("trunnion-ac")
    program = parse_program(Path(__file__).parent / "data" / "trunnion-ac-pole-pass-swing.nc", machine)
    options = PlanOptions.for_machine(machine, tolerance_mode="corner")
    result = plan_program(program, machine, options)
    low, high = machine.ranges()
    joints = result.trajectory.joints
    assert ((joints >= low - 1e-9) & (joints <= high + 1e-9)).all()
    assert fd_ratios(joints * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6


def test_has_fold_agrees_with_a_search_for_meeting_solutions():
    """has_fold (from the angles of the rotary axes and the tool axis) against brute force: on
    200,000 random rotary settings of each bundled machine, whether its two solutions ever meet
    (within 1e-3 rad) with the tool axis clear of a pole (over FOLD_CLEAR from it)."""
    from fircnc.kinematics import FOLD_CLEAR, forward_kinematics, has_fold, rotary_solutions, singular_distance, wrap_angle

    rng = np.random.default_rng(0)
    for path in MACHINE_FILES:
        machine = load_machine(path)
        rot = np.where(machine.rotary_mask)[0]
        q = np.zeros((200000, len(machine.joints)))
        q[:, rot] = rng.uniform(-np.pi, np.pi, (200000, 2))
        axis = forward_kinematics(machine, q)[1]
        angles = rotary_solutions(machine, axis)[0]
        gap = np.abs(wrap_angle(angles[:, 0] - angles[:, 1])).sum(axis=1)
        clear = singular_distance(machine, axis) > FOLD_CLEAR
        assert has_fold(machine) == bool((gap[clear] < 1e-3).any()), path.stem


def test_row_reductions_are_numpys():
    """The row reductions that replace numpy's slow small-axis ones give numpy's numbers: max
    and any exactly at every width, sums exactly on the 2x2 rows they are used on."""
    from fircnc.rows import any_rows, max_rows, sum_rows

    rng = np.random.default_rng(7)
    for shape in [(500, 2, 2), (500, 3, 5), (500, 5), (1, 3, 5), (0, 2, 2)]:
        x = rng.normal(size=shape)
        axes = tuple(range(1, len(shape)))
        np.testing.assert_array_equal(max_rows(x), x.max(axis=axes) if len(x) else np.empty(0))
        np.testing.assert_array_equal(any_rows(x > 1.0), (x > 1.0).any(axis=axes))
    x = rng.normal(size=(500, 2, 2))
    np.testing.assert_array_equal(sum_rows(x), x.sum(axis=(1, 2)))
    np.testing.assert_array_equal(sum_rows(x[:, ::-1]), x[:, ::-1].sum(axis=(1, 2)))  # a strided view


def _head_bc_c_range(limit_deg: float):
    """head-bc with C limited to +-``limit_deg`` deg (its cables; +-360 bundled)."""
    import copy

    from conftest import machine_dict
    from fircnc.machine import machine_from_dict

    data = copy.deepcopy(machine_dict("head-bc"))
    data["joints"]["C"].update(min=-limit_deg, max=limit_deg)
    return machine_from_dict(data, where=f"head-bc-c{limit_deg:g}")


def _tilted(theta_deg: np.ndarray, phi_deg: np.ndarray) -> np.ndarray:
    """Unit tool axes tilted ``theta_deg`` from Z towards the azimuth ``phi_deg``."""
    t, p = np.radians(theta_deg), np.radians(phi_deg)
    return np.column_stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)])


def test_a_history_goes_on_through_the_pole_the_way_round_its_range_allows():
    """head-bc, C limited to +-200 deg: on B > 0, C is the tilt's azimuth. From a history at
    azimuth 190 deg (C 190, B 30) the tool axis tilts up through the vertical and down towards
    azimuth 10, then on to 60. Straight through the pole C stays at 190 while B changes sign, and
    the azimuths 10 -> 60 then take C to 240, past its range; the other solution from the history
    jumps 180 deg in one tick. The motion that can be made turns C at the pole: by -180 deg (the
    way round that stays in range; +180 would take it to 370), ending at C 60, B 30 (analytic).
    Before, the IK returned the jump (in range), which no feed repair can follow; and it never
    tried -pi for a half turn that wrapped to +pi."""
    machine = _head_bc_c_range(200.0)
    c, b = machine.joint_names.index("C"), machine.joint_names.index("B")
    down = np.linspace(30.0, 0.0, 200)
    theta = np.concatenate([np.full(3, 30.0), down, down[::-1][1:], np.full(200, 30.0)])
    phi = np.concatenate([np.full(3 + 200, 190.0), np.full(199, 10.0), np.linspace(10.0, 60.0, 200)])
    axis = _tilted(theta, phi)
    tip = np.zeros((len(axis), 3))
    history = np.zeros((3, len(machine.joints)))
    history[:, c], history[:, b] = np.radians(190.0), np.radians(30.0)
    history = linear_solve(machine, history, tip[:3])
    q = inverse_kinematics(machine, tip, axis, history=history, singular_cone=0.01)
    assert jump_from_history(machine, q, history) is None
    np.testing.assert_allclose(np.degrees(q[-1, [c, b]]), [60.0, 30.0], atol=1e-6)
    assert np.all(np.abs(np.degrees(q[:, c])) <= 200.0 + 1e-9)
    assert np.abs(np.diff(q[:, machine.rotary_mask], axis=0)).max() < 0.5  # no jump anywhere
    tip2, axis2 = forward_kinematics(machine, q)
    away = theta > 2.0  # outside the bridged cone the tool axis is the one asked for
    np.testing.assert_allclose(axis2[away], axis[away], atol=1e-9)
    # with the range wide enough, straight through the pole: C stays, B changes sign
    wide = _head_bc_c_range(300.0)
    q_wide = inverse_kinematics(wide, tip, axis, history=history, singular_cone=0.01)
    np.testing.assert_allclose(np.degrees(q_wide[-1, [c, b]]), [240.0, -30.0], atol=1e-6)


def test_jump_from_history_names_the_rotary_joint_that_steps():
    machine = load_machine("head-bc")
    c, b = machine.joint_names.index("C"), machine.joint_names.index("B")
    history = np.zeros((2, 5))
    joints = np.zeros((4, 5))
    joints[2:, 0] = 5.0  # a linear joint's step is motion, not a change of solution
    assert jump_from_history(machine, joints, history) is None
    joints[2:, c] = np.pi
    joints[2:, b] = 0.1
    assert jump_from_history(machine, joints, history) == (c, pytest.approx(np.pi))
    assert jump_from_history(machine, joints, None) is None
    assert jump_from_history(machine, joints[:2], history) is None  # nothing after the history


def test_chunked_row_wise_work_gives_the_whole_arrays_numbers():
    """The kinematics and the limit ratios computed chunk by chunk (rows.by_chunks, for the
    cache) give the numbers of one pass over the whole array: forward and inverse kinematics
    against the same functions run on single rows (no chunk seam can matter there), the limit
    ratio series against finite differences written out here, over chunk seams with margins."""
    from fircnc import rows
    from fircnc.kinematics import linear_joints, linear_solve, rotary_solutions
    from fircnc.measure import leading_limit_ratios, limit_ratio_series, worst_limit_ratios

    machine = load_machine("trunnion-bc-offset")
    rng = np.random.default_rng(11)
    n = 70
    q = np.column_stack([rng.uniform(-50, 50, (n, 3)), rng.uniform(-1.5, 1.5, n), rng.uniform(-3, 3, n)])
    tip, axis = forward_kinematics(machine, q)
    for k in range(0, n, 17):  # single rows: no chunk at all
        one_tip, one_axis = forward_kinematics(machine, q[k:k + 1])
        np.testing.assert_allclose(one_tip[0], tip[k], atol=1e-12)
        np.testing.assert_allclose(one_axis[0], axis[k], atol=1e-15)
    small = 8  # chunks of 8 rows, seams everywhere
    np.testing.assert_array_equal(rows.by_chunks(lambda x: forward_kinematics(machine, x)[0], q, rows=small), tip)
    chunked = rows.by_chunks(lambda a: rotary_solutions(machine, a), axis, rows=small)
    for got, whole in zip(chunked, rotary_solutions(machine, axis)):
        np.testing.assert_array_equal(got, whole)
    np.testing.assert_array_equal(rows.by_chunks(lambda a, b: linear_solve(machine, a, b), q, tip, rows=small),
                                  linear_solve(machine, q, tip))
    np.testing.assert_allclose(linear_solve(machine, q, tip), q, atol=1e-9)  # the linear joints back
    # from the rotary columns alone (what the inverse kinematics keeps of its labellings), the same
    # numbers as filling the whole array first, over chunk seams too
    rotary = q[:, machine.rotary_mask]
    np.testing.assert_array_equal(linear_joints(machine, rotary, tip), linear_solve(machine, q, tip))
    np.testing.assert_array_equal(rows.by_chunks(lambda a, b: linear_joints(machine, a, b), rotary, tip, rows=small),
                                  linear_solve(machine, q, tip))

    joints = np.cumsum(rng.normal(size=(3 * rows.CACHE_ROWS + 5, 5)), axis=0)
    rate = 1000.0
    ratios = limit_ratio_series(machine, joints, rate)
    limits = machine.limit_table()
    expected = np.zeros_like(ratios)
    d1 = joints[1:] - joints[:-1]
    d2 = d1[1:] - d1[:-1]
    d3 = d2[1:] - d2[:-1]
    expected[1:len(d1) + 1, 0] = np.abs(d1 * rate) / limits[:, 0]  # each difference at the middle of its span
    expected[1:len(d2) + 1, 1] = np.abs(d2 * rate**2) / limits[:, 1]
    expected[2:len(d3) + 2, 2] = np.abs(d3 * rate**3) / limits[:, 2]
    np.testing.assert_array_equal(ratios, expected)  # the seams of its chunks (CACHE_ROWS) included
    np.testing.assert_array_equal(worst_limit_ratios(machine, joints, rate), expected.max(axis=2))
    for count in (0, 1, 7, rows.CACHE_ROWS + 1, len(joints)):  # the first rows from the joints they need alone
        np.testing.assert_array_equal(leading_limit_ratios(machine, joints, rate, count), expected[:count])
    assert len(joints) > 3 * rows.CACHE_ROWS


def test_a_labelling_skipped_in_the_flip_tries_could_never_have_been_chosen():
    """The inverse kinematics skips the linear joints of a labelling whose rotary key already
    puts it after the best solution so far (_surely_after): for every linear joints' excess
    that the full key could take, it would come after indeed (brute force over a grid)."""
    from fircnc.kinematics import _surely_after

    rng = np.random.default_rng(3)
    excesses = [0.0, 1e-3, 0.5, 2.0]
    skipped = 0
    for _ in range(400):
        rot_excess = float(rng.choice(excesses))
        rotary_key = (rot_excess > 0.0, bool(rng.integers(2)), rot_excess, float(rng.random()), float(rng.random()))
        best_excess = float(rng.choice(excesses))
        best = (best_excess > 0.0, bool(rng.integers(2)), best_excess, float(rng.random()), float(rng.random()))
        if not _surely_after(rotary_key, best):
            continue
        skipped += 1
        for linear_excess in [0.0, 1e-4, 0.7, 5.0]:  # the excess over all joints: at least the rotary one
            excess = max(rot_excess, linear_excess)
            full = (excess > 0.0, rotary_key[1], excess, rotary_key[3], rotary_key[4])
            assert full > best
    assert skipped > 50
    assert not _surely_after((False, False, 0.0, 0.0, 0.0), (True, True, 9.0, 9.0, 9.0))  # in range: solved
    assert not _surely_after((True, False, 1.0, 0.0, 0.0), None)
