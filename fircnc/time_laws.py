"""The quintic smoothstep time law of turns at rest (a pole turn, the start turn, a move in rotary
angles turned on the pole): its peaks and the shortest time a joint path takes on it within the
joint limits. Units: s, and the joints' (mm, rad). No I/O.
"""

from __future__ import annotations

import numpy as np

# peaks of the quintic smoothstep 10 u^3 - 15 u^4 + 6 u^5 over u in [0, 1] and its derivatives
QUINTIC_VELOCITY, QUINTIC_ACCELERATION, QUINTIC_JERK = 15.0 / 8.0, 10.0 / np.sqrt(3.0), 60.0


def quintic_turn_time(first: np.ndarray, second: np.ndarray, third: np.ndarray, limits: np.ndarray) -> float:
    """Shortest time (s) of a quintic smoothstep s(t) along a joint path q(s), s from 0 to 1,
    within each joint's limits ``limits`` (n, 3: V, A, J). ``first``, ``second``, ``third`` (n)
    are the largest |dq/ds|, |d2q/ds2|, |d3q/ds3| per joint. By the chain rule,
    |q'| <= |dq/ds| 1.875 / T, |q''| <= (|d2q/ds2| 1.875^2 + |dq/ds| 5.774) / T^2 and
    |q'''| <= (|d3q/ds3| 1.875^3 + 3 |d2q/ds2| 1.875 * 5.774 + |dq/ds| 60) / T^3."""
    v, a, j = QUINTIC_VELOCITY, QUINTIC_ACCELERATION, QUINTIC_JERK
    need_v = v * first / limits[:, 0]
    need_a = np.sqrt((v * v * second + a * first) / limits[:, 1])
    need_j = np.cbrt((v ** 3 * third + 3 * v * a * second + j * first) / limits[:, 2])
    return float(np.max([need_v, need_a, need_j]))
