"""Overlapping times T_k of the corners between consecutive velocity pulses.

The paper's two-pulse corner analysis: the tool-tip error of Eq. (9) (corner mode: the distance
from the corner point to the blend midpoint), the tool-axis error of Eqs. (12)-(13), and, in
contour mode, a 1-D root find per corner on the closed form of the two-pulse blend for its
largest distance from the programmed path. Valid while only the two pulses of a corner overlap:
the planner measures and repairs the rest. Units: mm, s, rad. No I/O.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import numpy as np

from fircnc.fir import FirChain
from fircnc.rows import row_norm

if TYPE_CHECKING:
    from fircnc.planner import PlanOptions

NO_CORNER_SPEED = 1e-9  # mm/s: a velocity change below this is no corner (full overlap)


def tool_tip_overlap(dv_p: np.ndarray, tolerance: np.ndarray, fir: FirChain) -> np.ndarray:
    """T_k for the tool-tip error, Eq. (9): the blend midpoint is e(T_k) |F2 t2 - F1 t1| from the corner.

    ``dv_p`` (K,3) is F_p2 t_p2 - F_p1 t_p1 in mm/s, ``tolerance`` (K) mm.
    """
    speed = np.linalg.norm(dv_p, axis=1)
    factor = np.where(speed > NO_CORNER_SPEED, tolerance / np.maximum(speed, NO_CORNER_SPEED), np.inf)
    return np.where(np.isinf(factor), fir.total_delay, fir.overlap_for_deviation_factor(np.where(np.isinf(factor), 0, factor)))


def orientation_overlap(dv_p: np.ndarray, dv_q: np.ndarray, corner_axis: np.ndarray, tolerance: np.ndarray,
                        tool_offset: float, fir: FirChain) -> np.ndarray:
    """T_k for the tool-axis error, Eqs. (10)-(13).

    At the blend midpoint Q - P = H O_2 + (dv_q - dv_p) e(T_k) (Eq. 11), so with
    M = (dv_q - dv_p) / H the angle to O_2 reaches ``tolerance`` (rad) where
    (|M|^2 cos^2 - (O_2.M)^2) e^2 + 2 (cos^2 - 1)(O_2.M) e + cos^2 - 1 = 0:
    Eq. (12) with e = T_k^3 / (48 T1 T2) and Eq. (13) with e = (3 (T_k - T2)^2 + T2^2) / (24 T1)
    are this quadratic written in T_k. The smallest admissible root e gives T_k.
    """
    m = (dv_q - dv_p) / tool_offset
    cos2 = np.cos(tolerance) ** 2
    o_m = np.einsum("ni,ni->n", corner_axis, m)
    a = cos2 * np.einsum("ni,ni->n", m, m) - o_m**2
    b = 2.0 * (cos2 - 1.0) * o_m
    c = cos2 - 1.0
    disc = b * b - 4.0 * a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    q = -0.5 * (b + np.where(b >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        roots = np.stack([np.where(np.abs(a) > 1e-300, q / a, np.inf), np.where(q != 0, c / q, np.inf)], axis=1)
    ok = (disc >= 0)[:, None] & np.isfinite(roots) & (roots > 0)
    with np.errstate(invalid="ignore"):
        ok &= (1.0 + np.where(ok, roots, 0.0) * o_m[:, None]) > 0  # same side as O_2 (squaring lost the sign)
    e = np.where(ok, roots, np.inf).min(axis=1)
    return np.where(np.isfinite(e), fir.overlap_for_deviation_factor(np.where(np.isfinite(e), e, 0)), fir.total_delay)


_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0
GOLDEN_STEPS = 12  # the bracketed maximum's position to 0.618^12 = 0.3 % of two grid steps


def contour_overlap(tip_disp: np.ndarray, pulse: np.ndarray, tolerance: np.ndarray, fir: FirChain,
                    points: int = 32, iterations: int = 6) -> np.ndarray:
    """T_k (K-1) at which the blend of two moves deviates from the programmed path by ``tolerance``.

    The local two-pulse blend around corner k, in the closed form, is
    P(t) = corner - D_k (1 - f_k(t)) + D_k+1 f_k+1(t); its largest distance to the two segments
    over the blend window grows with T_k, and a bracketed root find (Illinois) gives the largest
    T_k found within the tolerance (a 1-D root find per corner, all corners at once).
    ``tip_disp`` (K,3) mm, ``pulse`` (K) s, ``tolerance`` (K-1) mm.
    """
    return contour_pair_overlap(tip_disp[:-1], tip_disp[1:], pulse[:-1], pulse[1:], tolerance, fir, points,
                                iterations)


def _blend_deviation(d1: np.ndarray, d2: np.ndarray, tv1: np.ndarray, tv2: np.ndarray, fir: FirChain,
                     points: int) -> Callable[[np.ndarray], np.ndarray]:
    """The function T_k -> largest distance (mm) of the two-pulse blend of moves ``d1``, ``d2``
    (n,3 mm; pulses ``tv1``, ``tv2`` s) from the two segments, for n corners at once."""
    td = fir.total_delay
    u = np.linspace(0.0, 1.0, points)

    def distance(tk: np.ndarray, uu: np.ndarray) -> np.ndarray:
        start2 = tv1 + td - tk
        t = start2[:, None] + tk[:, None] * uu  # the window where both moves are under way
        f1 = fir.pulse_fraction(t, tv1[:, None])
        f2 = fir.pulse_fraction(t - start2[:, None], tv2[:, None])
        p = -d1[:, None, :] * (1 - f1)[..., None] + d2[:, None, :] * f2[..., None]  # corner at the origin
        dist = []
        for seg_start, seg in ((-d1, d1), (np.zeros_like(d2), d2)):
            l2 = np.maximum(np.einsum("ki,ki->k", seg, seg), 1e-300)[:, None]
            rel = p - seg_start[:, None, :]
            s = np.clip(np.einsum("kmi,ki->km", rel, seg) / l2, 0, 1)
            dist.append(row_norm(rel - s[..., None] * seg[:, None, :]))
        return np.minimum(*dist)

    def deviation(tk: np.ndarray) -> np.ndarray:
        # the distance to a polyline has a cusp where the nearest segment changes: bracket the
        # maximum on a grid, then close in on it by golden-section search (unimodal there)
        coarse = distance(tk, np.broadcast_to(u, (len(tk), points)))
        i = np.argmax(coarse, axis=1)
        a = u[np.maximum(i - 1, 0)]
        b = u[np.minimum(i + 1, points - 1)]
        m1, m2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        both = distance(tk, np.stack([m1, m2], axis=1))
        f1, f2 = both[:, 0], both[:, 1]
        for _ in range(GOLDEN_STEPS):
            left = f1 < f2  # the maximum lies in [m1, b]: m2 becomes the new m1, and vice versa
            a = np.where(left, m1, a)
            b = np.where(left, b, m2)
            m1, m2 = np.where(left, m2, b - _GOLDEN * (b - a)), np.where(left, a + _GOLDEN * (b - a), m1)
            fresh = distance(tk, np.where(left, m2, m1)[:, None])[:, 0]
            f1, f2 = np.where(left, f2, fresh), np.where(left, fresh, f1)
        return np.maximum(coarse.max(axis=1), np.maximum(f1, f2))

    return deviation


def contour_pair_overlap(d1: np.ndarray, d2: np.ndarray, tv1: np.ndarray, tv2: np.ndarray, tolerance: np.ndarray,
                         fir: FirChain, points: int = 32, iterations: int = 6) -> np.ndarray:
    """:func:`contour_overlap` for independent corners, each given by its two moves ``d1``,
    ``d2`` (n,3 mm) and pulses ``tv1``, ``tv2`` (n, s). A corner whose full overlap (T_k = Td)
    stays within its tolerance takes it; only the others are root-found."""
    td = fir.total_delay
    tolerance = np.asarray(tolerance, dtype=float) * np.ones(len(d1))
    out = np.full(len(d1), td)
    full = _blend_deviation(d1, d2, tv1, tv2, fir, points)(out)
    todo = np.where(full > tolerance)[0]
    if not len(todo):
        return out
    deviation = _blend_deviation(d1[todo], d2[todo], tv1[todo], tv2[todo], fir, points)
    # Illinois (regula falsi with halving of the stale end's value) on the cube roots, which
    # are nearly linear in T_k (the deviation grows as T_k^3 while T_k <= 2 T2, Eq. 9):
    # lo stays within the tolerance, hi over it; both close in on the root, lo is returned
    level = np.cbrt(tolerance[todo])
    lo = np.zeros(len(todo))
    hi = np.full(len(todo), td)
    g_lo = -level
    g_hi = np.cbrt(full[todo]) - level
    side = np.zeros(len(todo))
    for _ in range(iterations):
        with np.errstate(divide="ignore", invalid="ignore"):
            mid = np.where(g_hi > g_lo, hi - g_hi * (hi - lo) / (g_hi - g_lo), 0.5 * (lo + hi))
        width = hi - lo
        mid = np.clip(mid, lo + 1e-3 * width, hi - 1e-3 * width)  # keep the bracket shrinking
        g = np.cbrt(deviation(mid)) - level
        ok = g <= 0
        lo, g_lo = np.where(ok, mid, lo), np.where(ok, g, np.where(side < 0, 0.5 * g_lo, g_lo))
        hi, g_hi = np.where(ok, hi, mid), np.where(ok, np.where(side > 0, 0.5 * g_hi, g_hi), g)
        side = np.where(ok, 1.0, -1.0)
    out[todo] = lo
    return out


def corner_overlaps(way: np.ndarray, pulse: np.ndarray, axis: np.ndarray, corner_pos: np.ndarray,
                    corner_ori: np.ndarray, options: PlanOptions, fir: FirChain, corners: np.ndarray) -> np.ndarray:
    """Overlapping time T_k of the listed corners (corner k joins moves k and k+1), in s.

    The smaller of the tool-tip one - Eq. (9) in corner mode (distance from the corner point),
    :func:`contour_overlap` in contour mode - and the tool-axis one, Eqs. (12)-(13). Zero
    tolerance gives T_k = 0 (exact stop). Where more than two pulses overlap the analysis no
    longer bounds the error; the planner measures and repairs it. ``way`` (W, 6) P and Q
    waypoints, ``pulse`` (K) s, ``axis`` (W, 3) programmed tool axes.
    """
    out = np.empty(len(corners))
    for lo in range(0, len(corners), 4096):
        c = corners[lo:lo + 4096]
        # each corner alone: its two moves, three waypoints
        w = np.stack([way[c], way[c + 1], way[c + 2]], axis=1)  # (n, 3, 6)
        disp = np.diff(w, axis=1)
        p = pulse[np.stack([c, c + 1], axis=1)]
        vel = disp / p[..., None]
        dv = vel[:, 1] - vel[:, 0]
        if options.tolerance_mode == "contour":
            t_p = contour_pair_overlap(disp[:, 0, :3], disp[:, 1, :3], p[:, 0], p[:, 1], corner_pos[c], fir)
        else:
            t_p = tool_tip_overlap(dv[:, :3], corner_pos[c], fir)
        t_o = orientation_overlap(dv[:, :3], dv[:, 3:], axis[c + 1], corner_ori[c], options.tool_offset, fir)
        out[lo:lo + 4096] = np.where((corner_pos[c] <= 0) | (corner_ori[c] <= 0), 0.0, np.minimum(t_p, t_o))
    return out
