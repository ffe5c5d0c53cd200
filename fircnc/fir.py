"""Closed-form response of a chain of FIR (moving-average) filters.

A chain of ``n`` box filters with delays ``T_1 >= T_2 >= ... >= T_n`` (Eq. 1-2 of the paper)
turns a unit velocity step into a piecewise polynomial. Its displacement is

    R(t) = sum_{S subset of {1..n}} (-1)^|S| rho(t - sum_{i in S} T_i) / prod_i T_i,
    rho(t) = max(t, 0)^(n+1) / (n+1)!

(for ``n = 2`` this is the expression in the method notes). A velocity pulse of duration
``Tv`` and unit area contributes ``[R(t) - R(t - Tv)] / Tv``: the fraction of the move done at
time ``t`` after the pulse starts; it is exactly 1 after ``Tv + Td`` (Eq. 5, ``Td = sum T_i``).

Units: seconds throughout. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np


@dataclass(frozen=True)
class FirChain:
    """A chain of box filters, delays in seconds, sorted longest first."""

    delays: tuple[float, ...]
    _subset_shift: np.ndarray = field(init=False, repr=False, compare=False)
    _subset_sign: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        delays = tuple(sorted((float(d) for d in self.delays), reverse=True))
        if not delays or any(d <= 0 for d in delays):
            raise ValueError("FIR delays must be a non-empty list of positive seconds")
        object.__setattr__(self, "delays", delays)
        shifts, signs = [], []
        for size in range(len(delays) + 1):
            for subset in combinations(delays, size):
                shifts.append(sum(subset))
                signs.append((-1.0) ** size)
        object.__setattr__(self, "_subset_shift", np.array(shifts))
        object.__setattr__(self, "_subset_sign", np.array(signs))

    @property
    def order(self) -> int:
        """Number of filters n in the chain."""
        return len(self.delays)

    @property
    def total_delay(self) -> float:
        """Td = T_1 + ... + T_n, Eq. (5), in s."""
        return float(sum(self.delays))

    def step(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Response of the chain to a unit velocity step at t = 0.

        ``derivative`` 0 gives the displacement R(t) (s), 1 the velocity S(t) (unitless, 0..1),
        2 the acceleration (1/s), 3 the jerk (1/s^2). The displacement uses its exact linear
        form ``t - Td/2`` once the step response is complete, which keeps long pulses free of
        cancellation error.
        """
        t = np.asarray(t, dtype=float)
        n = self.order
        power = n + 1 - derivative
        if power < 0:
            raise ValueError(f"a chain of {n} filters has no derivative {derivative} of its displacement")
        scale = math.factorial(power) * math.prod(self.delays)
        shifted = t[..., None] - self._subset_shift
        if power == 0:
            terms = (shifted >= 0).astype(float)
        else:
            terms = np.maximum(shifted, 0.0) ** power
        value = (terms * self._subset_sign).sum(axis=-1) / scale
        td = self.total_delay
        if derivative == 0:
            value = np.where(t >= td, t - 0.5 * td, value)
        elif derivative == 1:
            value = np.where(t >= td, 1.0, value)
        else:
            value = np.where(t >= td, 0.0, value)
        return value

    def pulse_fraction(self, tau: np.ndarray, pulse: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Fraction of a move done ``tau`` s after its velocity pulse of ``pulse`` s starts.

        Derivative 0 is in [0, 1]: 0 before the pulse, exactly 1 from ``pulse + Td`` on.
        Higher derivatives are per s^derivative; multiply by the move's displacement.
        """
        tau = np.asarray(tau, dtype=float)
        pulse = np.asarray(pulse, dtype=float)
        value = (self.step(tau, derivative) - self.step(tau - pulse, derivative)) / pulse
        if derivative == 0:
            value = np.where(tau >= pulse + self.total_delay, 1.0, np.clip(value, 0.0, 1.0))
        return value

    def corner_deviation_factor(self, overlap: np.ndarray) -> np.ndarray:
        """e(T_k) = R(T_k / 2), in s: the corner-to-blend-midpoint vector is e * (F2 t2 - F1 t1).

        For two filters this is T_k^3 / (48 T1 T2) for T_k <= 2 T2 and
        ((T_k - T2)^2 + T2^2 / 3) / (8 T1) above: exactly Eq. (9) solved for the error.
        Valid while only the two pulses of the corner overlap and T_k / 2 <= both pulses.
        """
        return self.step(0.5 * np.asarray(overlap, dtype=float))

    def overlap_for_deviation_factor(self, factor: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`corner_deviation_factor`: the overlap time T_k (s) for e (s).

        Two filters use the closed form of Eq. (9); other chains bisect the monotone R.
        The result is capped at Td (no dwell at all).
        """
        factor = np.maximum(np.asarray(factor, dtype=float), 0.0)
        td = self.total_delay
        if self.order == 2:
            t1, t2 = self.delays
            low = np.cbrt(48.0 * t1 * t2 * factor)
            high = t2 + np.sqrt(np.maximum(8.0 * t1 * factor - t2 * t2 / 3.0, 0.0))
            overlap = np.where(low <= 2.0 * t2, low, high)
        elif self.order == 1:
            overlap = np.sqrt(8.0 * self.delays[0] * factor)
        else:
            lo = np.zeros_like(factor)
            hi = np.full_like(factor, td)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                below = self.corner_deviation_factor(mid) < factor
                lo = np.where(below, mid, lo)
                hi = np.where(below, hi, mid)
            overlap = 0.5 * (lo + hi)
        return np.minimum(overlap, td)
