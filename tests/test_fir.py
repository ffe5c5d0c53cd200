"""The FIR chain in closed form against brute-force discrete convolution and Eq. (4), (7), (9)."""

import numpy as np
import pytest

from fircnc.fir import FirChain


@pytest.mark.parametrize("delays", [(0.1,), (0.1, 0.06), (0.1, 0.06, 0.02)])
def test_pulse_response_matches_numeric_convolution(delays):
    dt = 1e-5
    pulse = 0.37
    chain = FirChain(delays)
    t = np.arange(0, pulse + sum(delays) + 0.05, dt)
    v = ((t >= 0) & (t < pulse)).astype(float) / pulse
    for d in delays:
        kernel = np.ones(int(round(d / dt))) / round(d / dt)
        v = np.convolve(v, kernel)[: len(t)]
    position = np.cumsum(v) * dt
    closed = chain.pulse_fraction(t, pulse)
    assert np.abs(closed - position).max() < 5e-4  # discretisation error of the brute force
    velocity = chain.pulse_fraction(t, pulse, derivative=1)
    assert np.abs(velocity - v).max() < 0.01 / pulse


def test_single_filter_is_trapezoid_eq4():
    chain = FirChain((0.1,))
    pulse, feed = 0.5, 20.0
    t = np.array([0.05, 0.3, 0.55])
    v = feed * pulse * chain.pulse_fraction(t, pulse, derivative=1)
    expected = [feed / 0.1 * 0.05, feed, feed / 0.1 * (-0.55 + pulse + 0.1)]
    np.testing.assert_allclose(v, expected, rtol=1e-12)


def test_end_point_is_exact_after_pulse_plus_delay():
    chain = FirChain((0.1, 0.06))
    for pulse in (1e-4, 0.013, 0.5, 123.456):
        tau = np.array([pulse + 0.16, pulse + 0.16 + 1e-7, pulse + 10])
        assert np.all(chain.pulse_fraction(tau, pulse) == 1.0)
        assert chain.pulse_fraction(np.array([0.0, -1.0]), pulse).tolist() == [0.0, 0.0]


def test_corner_factor_is_eq9_for_two_filters():
    t1, t2 = 0.1, 0.06
    chain = FirChain((t1, t2))
    tk = np.array([0.02, 0.1, 0.12, 0.16])
    expected = np.where(tk <= 2 * t2, tk**3 / (48 * t1 * t2), ((tk - t2) ** 2 + t2**2 / 3) / (8 * t1))
    np.testing.assert_allclose(chain.corner_deviation_factor(tk), expected, rtol=1e-12)
    np.testing.assert_allclose(chain.overlap_for_deviation_factor(expected), tk, rtol=1e-9)


def test_eq7_two_axis_corner():
    # Eq. (7): equal feeds F, corner angle beta: |F t2 - F t1| = 2 F sin(beta/2); Eq. (9) = Eq. (7)
    t1, t2, f, eps = 0.1, 0.06, 30.0, 0.05
    chain = FirChain((t1, t2))
    beta = np.radians(100)
    tk7 = np.cbrt(24 * t1 * t2 * eps / (f * np.sin(beta / 2)))
    if tk7 > 2 * t2:
        tk7 = t2 + np.sqrt(4 * t1 * eps / (f * np.sin(beta / 2)) - t2**2 / 3)
    tk9 = chain.overlap_for_deviation_factor(eps / (2 * f * np.sin(beta / 2)))
    assert tk9 == pytest.approx(tk7, rel=1e-12)


def test_three_filter_inverse_by_bisection():
    chain = FirChain((0.1, 0.05, 0.02))
    tk = np.linspace(0.001, chain.total_delay, 17)
    np.testing.assert_allclose(chain.overlap_for_deviation_factor(chain.corner_deviation_factor(tk)), tk, atol=1e-12)


def test_bad_delays_are_refused():
    with pytest.raises(ValueError):
        FirChain(())
    with pytest.raises(ValueError):
        FirChain((0.1, 0.0))


def test_one_chain_per_sample_equals_the_shared_chain():
    """chain_pulse_fraction with a chain per sample gives each sample what its own FirChain gives."""
    from fircnc.fir import chain_pulse_fraction

    rng = np.random.default_rng(3)
    delays = np.sort(rng.uniform(0.005, 0.2, (400, 2)), axis=1)[:, ::-1]
    pulse = rng.uniform(0.01, 2.0, 400)
    tau = rng.uniform(-0.1, 2.5, 400)
    for derivative in range(4):
        rows = chain_pulse_fraction(tau, pulse, delays, derivative)
        each = [FirChain(tuple(d)).pulse_fraction(np.array([t]), p, derivative)[0] for t, p, d in zip(tau, pulse, delays)]
        np.testing.assert_allclose(rows, each, rtol=1e-12, atol=1e-12)


def test_rest_to_rest_widths_are_the_shortest_feasible_chain():
    """Against a brute-force search over width triples: the chosen widths meet every limit of the
    box-chain model (peaks L/w1, L/(w1 w2), L/(w1 w2 w3)) and no feasible triple on a fine grid is
    shorter; where all three limits are reached it is the double-S profile L/V, V/A, A/J."""
    from fircnc.fir import rest_to_rest_widths

    v, a, j = 30.0, 500.0, 10000.0
    grid = np.geomspace(1e-3, 10.0, 240)
    w1, w2, w3 = np.meshgrid(grid, grid, grid, indexing="ij")
    ordered = (w1 >= w2) & (w2 >= w3)
    for length in (0.01, 0.2, 2.0, 20.0, 200.0):
        need = np.array([length / v]), np.array([length / a]), np.array([length / j])
        best = rest_to_rest_widths(*need)[0]
        assert best[0] >= best[1] >= best[2] > 0
        assert length / best[0] <= v * (1 + 1e-6) and length / (best[0] * best[1]) <= a * (1 + 1e-6)
        assert length / best.prod() <= j * (1 + 1e-6)
        feasible = ordered & (length / w1 <= v) & (length / (w1 * w2) <= a) & (length / (w1 * w2 * w3) <= j)
        brute = (w1 + w2 + w3)[feasible].min()
        assert best.sum() <= brute * (1 + 1e-9)
        assert best.sum() >= brute * (1 - 0.05)  # the grid's resolution: no better shape was missed
    long_move = rest_to_rest_widths(np.array([200 / v]), np.array([200 / a]), np.array([200 / j]))[0]
    np.testing.assert_allclose(long_move, [200 / v, v / a, a / j], rtol=1e-12)
