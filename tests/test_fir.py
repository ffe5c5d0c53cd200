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
