"""The paper's worked example (Table 1) reproduced, and its machine's limits respected."""

import numpy as np
import pytest

from conftest import SAMPLES, fd_ratios, unlimited, write_program
from fircnc.fir import FirChain
from fircnc.gcode import parse_program
from fircnc.pipeline import interpolate
from fircnc.corners import orientation_overlap
from fircnc.writers.csv import read_csv, write_csv

TABLE1_REDUCED = """G21 G90 G94
G1 X0 Y0 Z0 I-0.108 J-0.365 K0.925 F1692
X12 Y3 Z4.5 I0.518 J-0.155 K0.841
F1572 X6 Y12 Z6 I0.142 J0.381 K0.914
"""


@pytest.fixture(scope="module")
def reduced(tmp_path_factory):
    path = write_program(tmp_path_factory.mktemp("paper"), TABLE1_REDUCED)
    # the paper's scheme: every move on the fixed filters (on its own, an exact stop of this
    # unlimited machine would be faster than the blend)
    return interpolate(path, unlimited(), tolerance_mode="corner", own_filters=False)


def test_feeds_are_the_reported_ones_when_limits_do_not_bind(reduced):
    plan = reduced.result.plan
    np.testing.assert_allclose(plan.feed, [28.2, 26.2], rtol=1e-12)
    assert reduced.result.feed_scale.tolist() == [1.0, 1.0]
    # synchronised Q path: Fq = Fp Lq / Lp, the paper's 29.4 and 27.8 mm/s
    np.testing.assert_allclose(plan.axis_feed, [29.47, 27.78], atol=0.006)


def test_overlap_time_is_125_9_ms(reduced):
    assert reduced.result.plan.overlap[0] == pytest.approx(0.1259, abs=5e-5)


def test_corner_errors_at_blend_midpoint(reduced):
    dist, angle = reduced.result.corner_distance, reduced.result.corner_angle
    assert dist[0] == pytest.approx(0.300, abs=5e-4)  # exactly the tolerance, Eq. (9)
    assert angle[0] == pytest.approx(0.0154, abs=5e-5)  # 15.4 mrad, Eqs. (10)-(11)


def test_cycle_time_and_contour_deviation(reduced):
    r = reduced.result
    assert r.plan.duration == pytest.approx(1.0777, abs=5e-4)
    assert r.exact_stop_duration == pytest.approx(1.2036, abs=5e-4)
    # the true path deviation is smaller than the corner distance (method notes: 0.18 mm)
    assert r.tip_error.max() == pytest.approx(0.18, abs=0.01)


def test_orientation_quadratic_is_eqs_12_13_literally():
    """Solve Eq. (12) (in x = T_k^3) and the quartic Eq. (13) with numpy and compare."""
    t1, t2 = 0.1, 0.06
    fir = FirChain((t1, t2))
    rng = np.random.default_rng(3)
    for _ in range(40):
        o2 = rng.normal(size=3)
        o2 /= np.linalg.norm(o2)
        dv_p, dv_q = rng.normal(size=3) * 20, rng.normal(size=3) * 20
        eps = rng.uniform(0.005, 0.05)
        ours = orientation_overlap(dv_p[None], dv_q[None], o2[None], np.array([eps]), 1.0, fir)[0]
        cos2 = np.cos(eps) ** 2

        def admissible(tk):
            e = fir.corner_deviation_factor(tk)
            om = o2 + (dv_q - dv_p) * e
            return np.arccos(np.clip(om @ o2 / np.linalg.norm(om), -1, 1))

        m12 = (dv_q - dv_p) / (48 * t1 * t2)
        a, b, c = cos2 * m12 @ m12 - (o2 @ m12) ** 2, 2 * (cos2 - 1) * (o2 @ m12), cos2 - 1
        cands = [np.cbrt(r.real) for r in np.roots([a, b, c]) if abs(r.imag) < 1e-12 and r.real > 0]
        cands = [tk for tk in cands if tk <= 2 * t2 and abs(admissible(tk) - eps) < 1e-6]
        m13 = (dv_q - dv_p) / (24 * t1)
        f, g, h = cos2 * m13 @ m13 - (o2 @ m13) ** 2, (cos2 - 1) * (o2 @ m13), cos2 - 1
        quartic = [9 * f, -36 * t2 * f, 60 * t2**2 * f + 6 * g, -48 * t2**3 * f - 12 * t2 * g,
                   16 * t2**4 * f + 8 * t2**2 * g + h]
        cands += [r.real for r in np.roots(quartic) if abs(r.imag) < 1e-9 and 2 * t2 < r.real <= t1 + t2
                  and abs(admissible(r.real) - eps) < 1e-6]
        expected = min(cands) if cands else t1 + t2
        assert ours == pytest.approx(expected, abs=1e-9)


def test_paper_program_on_trunnion_ac_respects_limits(tmp_path, ac_machine):
    interp = interpolate(SAMPLES / "paper-table1.nc", ac_machine, tolerance_mode="corner")
    out = tmp_path / "paper.csv"
    write_csv(interp.trajectory, ac_machine, out)
    header, data = read_csv(out)
    assert header == ["t", "X", "Y", "Z", "A", "C", "tcp_x", "tcp_y", "tcp_z", "tool_i", "tool_j", "tool_k"]
    ratios = fd_ratios(data[:, 1:6], 1000.0, ac_machine)
    assert ratios.max() <= 1.0 + 1e-9
    # the feeds come down from 30 mm/s to about the paper's 28.2 / 26.2, with X and Z on their velocity limit
    feed = interp.result.plan.feed
    np.testing.assert_allclose(feed, [28.2, 26.2], rtol=0.015)
    assert ratios[0, [0, 2]].min() > 0.995
    # the CSV starts and ends at rest exactly on the programmed points
    program = parse_program(SAMPLES / "paper-table1.nc", ac_machine)
    np.testing.assert_array_equal(data[0, 6:9], program.tip[0])
    np.testing.assert_array_equal(data[-1, 6:9], program.tip[-1])
    np.testing.assert_allclose(data[-1, 9:12], program.axis[-1], atol=1e-15)


def test_contour_mode_times_the_corner_on_the_true_deviation(tmp_path):
    path = write_program(tmp_path, TABLE1_REDUCED)
    contour = interpolate(path, unlimited(), tolerance_mode="contour", own_filters=False).result
    corner = interpolate(path, unlimited(), tolerance_mode="corner", own_filters=False).result
    # the path deviation reaches the tolerance (less the orientation limit, if it binds), faster cycle
    assert contour.tip_error.max() <= 0.3 + 1e-9
    assert contour.plan.overlap[0] > corner.plan.overlap[0]
    assert contour.plan.duration < corner.plan.duration
    t_o = orientation_overlap(*_corner_vectors(contour.plan), np.array([0.03]), 1.0, contour.plan.fir)[0]
    if contour.plan.overlap[0] < t_o - 1e-6:  # tool tip binds: its deviation is the tolerance
        assert contour.tip_error.max() == pytest.approx(0.3, abs=2e-3)


def _corner_vectors(plan):
    vel = plan.displacement / plan.pulse[:, None]
    dv = vel[1] - vel[0]
    axis = (plan.waypoints[1, 3:] - plan.waypoints[1, :3]) / plan.tool_offset
    return dv[None, :3], dv[None, 3:], axis[None]


def test_the_contour_deviation_is_the_maximum_of_the_blend_distance():
    """The contour mode's deviation of a two-pulse blend from the two segments (a coarse grid, then
    golden-section search in the bracket of its maximum) against a brute-force grid of 20,001 points over
    the blend window: within 0.1 % below it and never over it (beyond rounding), for random
    corners of lengths 0.05-5 mm turning 3-170 deg at 3-30 mm/s and overlaps up to the filters'."""
    from fircnc.corners import _blend_deviation

    fir = FirChain((0.06, 0.03))
    rng = np.random.default_rng(8)
    n = 300
    turn = rng.uniform(0.05, 3.0, n)
    l1, l2 = rng.uniform(0.05, 5, n), rng.uniform(0.05, 5, n)
    d1 = np.stack([l1, np.zeros(n), np.zeros(n)], axis=1)
    d2 = np.stack([l2 * np.cos(turn), l2 * np.sin(turn), np.zeros(n)], axis=1)
    feed = rng.uniform(3, 30, n)
    tk = rng.uniform(0.005, fir.total_delay, n)
    found = _blend_deviation(d1, d2, l1 / feed, l2 / feed, fir, 32)(tk)
    dense = np.concatenate([_blend_deviation(d1[i:i + 50], d2[i:i + 50], l1[i:i + 50] / feed[i:i + 50],
                                             l2[i:i + 50] / feed[i:i + 50], fir, 20001)(tk[i:i + 50])
                            for i in range(0, n, 50)])
    # the dense grid's steps are 1/20000 of the window: the true maximum lies at most that far above it
    assert np.all(found <= dense * (1 + 1e-4) + 1e-12)
    assert np.all(found >= dense * (1 - 1e-3))
