"""Forward and inverse kinematics of 5-axis machines written as products of exponentials.

A machine has a tool chain (base -> tool tip) and a workpiece chain (base -> workpiece frame),
each a list of screw axes at home: ``T = exp(xi_1 q_1) exp(xi_2 q_2) ...``. The tool pose in
the workpiece frame is ``T_workpiece^-1 T_tool``. Internal units: mm and rad. Everything is
vectorised over samples (leading axis N). No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fircnc.machine import Joint, Machine
from fircnc.measure import angle_between
from fircnc.rows import any_rows, by_chunks, cross_rows, row_dot, row_norm, sum_rows, true_runs, unit_rows

_SINGULAR = 1e-9
BRIDGE_RAMP = 100  # samples over which a free axis at the start or end of a run ramps
BRIDGE_TURN = np.pi / 4  # rad a fast free axis at an edge of a long bridged run travels on while it comes to rest
BRIDGE_REACH = (3.0, 2.0, 1.5)  # distances from a singularity (in cones) within which a wider bridge is tried
BRIDGE_STENCIL = 4  # samples beside a bridge along the path from which its edge derivatives come
BRIDGE_REST = 10  # samples of a tool axis at rest within the cone that make a turn at rest
STOP_SHARE = 0.01  # a run whose tool axis moves this much slower somewhere than its fastest stops there
STOP_TURN = np.radians(10.0)  # a run with a stop is bridged along the path only if its free axis turns less
STOP_NEAR = 0.5  # (cones) a stop this near the pole turns the free axis in time
HISTORY_JUMP = 0.5  # rad: a step of the rotary joints from a history that the motion cannot make
TWO_PI = 2.0 * np.pi


class UnreachableError(ValueError):
    """No joint values reach the pose of sample ``index``."""

    def __init__(self, message: str, index: int) -> None:
        super().__init__(message)
        self.index = index


def _chains(machine: Machine) -> tuple[list[tuple[int, Joint]], list[tuple[int, Joint]]]:
    """(column, joint) of the tool chain and of the workpiece chain, base outwards."""
    tool = [(i, j) for i, j in enumerate(machine.joints) if j.chain == "tool"]
    work = [(i, j) for i, j in enumerate(machine.joints) if j.chain == "workpiece"]
    return tool, work


def _chain_translation(joints: list[tuple[int, Joint]], q: np.ndarray) -> tuple[list, np.ndarray]:
    """A chain's rotation factors (:func:`_chain_affine`) and its translation (N, 3) at ``q``."""
    rotations, trans, columns = _chain_affine(joints, q)
    for col, unit in columns.items():
        trans = trans + unit * q[:, col:col + 1]
    return rotations, trans


def forward_kinematics(machine: Machine, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool tip (N,3, mm) and unit tool axis (N,3) in the workpiece frame for joints ``q`` (N,5).

    ``q`` is in internal units (mm, rad), columns in ``machine.joints`` order:
    tip = R_w^T (t_tool - t_work), axis = R_w^T R_tool a.
    """
    return by_chunks(lambda rows: _forward_kinematics(machine, rows), np.atleast_2d(np.asarray(q, dtype=float)))


def _forward_kinematics(machine: Machine, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`forward_kinematics` of the rows ``q`` (N, 5)."""
    tool, work = _chains(machine)
    rot_t, trans_t = _chain_translation(tool, q)
    rot_w, trans_w = _chain_translation(work, q)
    tool_axis = np.broadcast_to(np.array(machine.tool_axis, dtype=float), (len(q), 3))
    return _apply_inverse(rot_w, trans_t - trans_w), _apply_inverse(rot_w, _apply(rot_t, tool_axis))


@dataclass(frozen=True)
class _RotaryFactor:
    """o_w = R(u1, s1 q[c1]) R(u2, s2 q[c2]) a: the tool axis as two rotations."""

    u1: np.ndarray
    u2: np.ndarray
    sign1: float
    sign2: float
    col1: int
    col2: int


def _rotary_factor(machine: Machine) -> _RotaryFactor:
    # R_wp^T R_tool: the workpiece chain's rotations reversed with negated angles, then the tool's.
    seq = [(np.array(j.axis), -1.0, i) for i, j in reversed(list(enumerate(machine.joints)))
           if j.is_rotary and j.chain == "workpiece"]
    seq += [(np.array(j.axis), 1.0, i) for i, j in enumerate(machine.joints)
            if j.is_rotary and j.chain == "tool"]
    (u1, s1, c1), (u2, s2, c2) = seq
    return _RotaryFactor(u1, u2, s1, s2, c1, c2)


def _rotation_angle(u: np.ndarray, x: np.ndarray, y: np.ndarray,
                    cone: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Paden-Kahan subproblem 1: angle (N) rotating x onto y about u (the nearest one when y is
    off x's cone); and where it is free: x within ``cone`` rad of the axis u. ``x`` may be one
    (3,) vector for all rows of ``y`` (N, 3)."""
    along = x @ u
    xp = x - along[..., None] * u
    free = np.broadcast_to(row_dot(xp, xp) < max(_SINGULAR, np.sin(cone)) ** 2, (len(y),))
    # with xp and yp the projections normal to u: (xp x yp) . u = y . (u x x), xp . yp = xp . y
    angle = np.arctan2(row_dot(y, cross_rows(u, x)), row_dot(xp, y))
    return angle, free


def rotary_solutions(machine: Machine, axis: np.ndarray,
                     singular_cone: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both rotary solutions for tool axes ``axis`` (N,3, workpiece frame).

    Paden-Kahan subproblem 2 (any pair of non-parallel axes, so non-orthogonal heads work).
    Returns angles (N, 2 branches, 2 rotary joints) in (-pi, pi], a mask (N, 2 branches,
    2 joints) of angles that are free: at a singularity, or within ``singular_cone`` rad of
    one (there the angle is ill-conditioned), and a mask (N) of unreachable axes.
    """
    f = _rotary_factor(machine)
    return by_chunks(lambda rows: _rotary_solutions(machine, f, rows, singular_cone), np.asarray(axis, dtype=float))


def _rotary_solutions(machine: Machine, f: _RotaryFactor, axis: np.ndarray,
                      singular_cone: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`rotary_solutions` of the rows ``axis`` (N, 3), with the machine's rotary factor ``f``."""
    p = np.array(machine.tool_axis)
    q = unit_rows(axis)
    u12 = float(f.u1 @ f.u2)
    cross = np.cross(f.u1, f.u2)
    denom = u12 * u12 - 1.0
    alpha = (u12 * (f.u2 @ p) - q @ f.u1) / denom
    beta = (u12 * (q @ f.u1) - f.u2 @ p) / denom
    gamma2 = (1.0 - alpha**2 - beta**2 - 2.0 * alpha * beta * u12) / (cross @ cross)
    unreachable = gamma2 < -1e-9
    gamma = np.sqrt(np.maximum(gamma2, 0.0))
    angles = np.empty((len(q), 2, 2))
    free = np.empty((len(q), 2, 2), dtype=bool)
    first, second = (0, 1) if f.col1 < f.col2 else (1, 0)  # output columns in joint order
    in_plane = alpha[:, None] * f.u1 + beta[:, None] * f.u2
    for b, sign in enumerate((1.0, -1.0)):
        c = in_plane + (sign * gamma)[:, None] * cross
        phi2, free[:, b, second] = _rotation_angle(f.u2, p, c, singular_cone)
        phi1, free[:, b, first] = _rotation_angle(f.u1, c, q, singular_cone)
        angles[:, b, first], angles[:, b, second] = f.sign1 * phi1, f.sign2 * phi2
    return angles, free, unreachable


def singular_distance(machine: Machine, axis: np.ndarray) -> np.ndarray:
    """Angle (N, rad) of each tool axis (N, 3, workpiece frame) to the nearest singular one: the
    first rotary factor's axis either way (where :func:`rotary_solutions` leaves its angle free)."""
    return np.arccos(np.minimum(np.abs(unit_rows(axis) @ _rotary_factor(machine).u1), 1.0))


FOLD_CLEAR = 0.05  # rad: a change of solution this far from a singularity is a fold's
FOLD_POINTS = 64  # points along a move in rotary angles checked for a fold


def singular_tool_axis(machine: Machine) -> tuple[str, tuple[float, float, float]]:
    """The joint that turns freely at the machine's singularity, and the unit tool axis (workpiece
    frame) of that singularity (its opposite is one too): the first rotary factor's axis u1,
    where :func:`rotary_solutions` leaves that joint's angle free."""
    f = _rotary_factor(machine)
    return machine.joints[f.col1].name, tuple(float(c) + 0.0 for c in np.round(f.u1, 6))


def has_fold(machine: Machine) -> bool:
    """Whether the two rotary solutions of ``machine`` meet anywhere clear of its singularities.

    The second rotary axis u2 carries the tool axis round a cone of half-angle theta2 (its angle
    to the tool axis); the first, u1 (at alpha to u2), turns that cone. The solutions meet where a
    cone about u1 touches it: at the angles alpha + theta2 and |alpha - theta2| from u1. At 0 or
    pi that is a pole (every orthogonal head and table); elsewhere a fold (a nutating head)."""
    f = _rotary_factor(machine)
    alpha = float(np.arccos(np.clip(f.u1 @ f.u2, -1.0, 1.0)))
    theta2 = float(np.arccos(np.clip(np.asarray(machine.tool_axis, dtype=float) @ f.u2, -1.0, 1.0)))
    touching = np.array([alpha + theta2, abs(alpha - theta2)]) % TWO_PI
    touching = np.minimum(touching, TWO_PI - touching)  # as an angle from u1, 0..pi
    return bool(((touching > FOLD_CLEAR) & (touching < np.pi - FOLD_CLEAR)).any())


def crosses_fold(machine: Machine, before: np.ndarray, after: np.ndarray) -> bool:
    """Whether the joints turning linearly from ``before`` to ``after`` (n_joints each; rad)
    pass from one rotary solution of their tool axis to the other away from a singularity: a
    fold, where the two solutions meet with the tool axis clear of the poles (a nutating head's
    B at 180 deg, its widest tilt). There the inverse kinematics, which follows the tool axis,
    turns back onto the other solution: the same tool pose on other joints than the programmed
    ones. (At a pole the solutions change over as programmed: the free axis is bridged.)"""
    if not has_fold(machine):
        return False
    rot = np.where(machine.rotary_mask)[0]

    def labels(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        axis = forward_kinematics(machine, q)[1]
        angles = rotary_solutions(machine, axis)[0]
        d0, d1 = (np.abs(wrap_angle(angles[:, b] - q[:, rot])).sum(axis=1) for b in range(2))
        return d1 < d0, np.abs(d1 - d0) > 1e-6, axis

    ends, clear, _ = labels(np.stack([before, after]))
    if not clear.all() or ends[0] == ends[1]:
        return False
    s = np.linspace(0.0, 1.0, FOLD_POINTS + 1)[:, None]
    label, clear, axis = labels(before + s * (after - before))
    at = np.flatnonzero(clear)
    for i, j in zip(at[:-1], at[1:]):
        if label[i] != label[j] and singular_distance(machine, axis[i:j + 1]).min() > FOLD_CLEAR:
            return True
    return False


ALONG_STEPS = 16  # points per move along which a solution is followed for the motion in sight (along_moves),
ALONG_FINEST = 1e-3  # rad: more near a singularity, down to this distance from it,
ALONG_MOST = 4096  # at most this many a move,
ALONG_POINTS = 500_000  # and about this many in all (where that leaves over ALONG_STEPS a move)


def along_moves(machine: Machine, tip: np.ndarray, axis: np.ndarray,
                steps: int = ALONG_STEPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The waypoints' tips (M+1, 3, mm) and tool axes with points along each move, as the planner
    runs it (P and Q = P + H O on their lines, so the axis is the normalised blend
    (1 - s) O_k + s O_k+1): a tool axis that passes near a singularity between two waypoints
    keeps its solution there, as the samples will, where the waypoints alone may step to the
    other. ``steps`` points per move, more where the axis comes near a singularity of
    ``machine`` (:func:`singular_distance`): steps of at most half the distance (down to
    :data:`ALONG_FINEST` rad of it; at most :data:`ALONG_MOST` points a move, about
    :data:`ALONG_POINTS` in all), so that the free axis turns between two points by well under
    the gap to the other solution. Also returns where each waypoint is among the points (M+1)."""
    def along(rows: np.ndarray, move: np.ndarray, share: np.ndarray) -> np.ndarray:
        inner = rows[move] + share[:, None] * (rows[move + 1] - rows[move])
        return np.concatenate([inner, rows[-1:]])

    moves = len(tip) - 1
    turn = angle_between(axis[:-1], axis[1:])
    move = np.repeat(np.arange(moves), steps)
    with np.errstate(invalid="ignore", divide="ignore"):  # an axis reversed within a move: nan, finest
        coarse = singular_distance(machine, along(axis, move, np.tile(np.arange(steps) / steps, moves)))
    near = np.minimum(coarse[:-1].reshape(moves, steps).min(axis=1), coarse[steps::steps]) - turn / (2 * steps)
    count = np.clip(np.ceil(2.0 * turn / np.fmax(near, ALONG_FINEST)), steps, ALONG_MOST).astype(int)
    if count.sum() > ALONG_POINTS:  # a program near the pole throughout: its finest share of the budget
        count = np.maximum(count * ALONG_POINTS // count.sum(), steps)
    move = np.repeat(np.arange(moves), count)
    share = (np.arange(len(move)) - np.repeat(np.cumsum(count) - count, count)) / count[move]
    blend = along(axis, move, share)
    length = row_norm(blend)
    keep = length > 1e-6  # an axis reversed within a move has no direction at its middle
    at_waypoint = (np.cumsum(keep) - 1)[np.append(np.cumsum(count) - count, len(blend) - 1)]
    return along(tip, move, share)[keep], blend[keep] / length[keep, None], at_waypoint


def joints_along(machine: Machine, tip: np.ndarray, axis: np.ndarray, start: np.ndarray | None = None,
                 after: np.ndarray | None = None, lookahead: tuple[np.ndarray, np.ndarray] | None = None,
                 points: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, bool]:
    """Joints (M+1, n; mm, rad) at the waypoints of the moves through ``tip`` and ``axis``
    (M+1, 3 each), and whether their path keeps within the ranges: one solution followed along
    the moves (:func:`along_moves`, or its result ``points`` where already computed), chosen
    within the ranges for the tool path ``lookahead`` after them too
    (:func:`solved_with_lookahead`), nearest the joints ``start``, or going on from the joints
    ``after`` (its pose the first point, a history). Raises :class:`UnreachableError` for a
    waypoint's tool axis."""
    tips, axes, at = along_moves(machine, tip, axis) if points is None else points
    history = None
    if after is not None:
        pose_tip, pose_axis = forward_kinematics(machine, np.asarray(after, dtype=float)[None, :])
        tips, axes, at, history = np.vstack([pose_tip, tips]), np.vstack([pose_axis, axes]), at + 1, after[None, :]
    joints = solved_with_lookahead(machine, tips, axes, lookahead, start=start, history=history)
    return joints[at], _range_excess(machine, joints) == 0.0


def solved_with_lookahead(machine: Machine, tip: np.ndarray, axis: np.ndarray,
                          lookahead: tuple[np.ndarray, np.ndarray] | None, **options):
    """:func:`inverse_kinematics` (with ``options``) of the rows ``tip`` and ``axis`` followed by
    the tool path ``lookahead`` (tips and axes, (L, 3) each), so that the solution is chosen
    within the ranges for that path too; the rows alone where the path leaves the rotary axes'
    reach (an :class:`UnreachableError` of the rows themselves is raised). Returns the result on
    every row solved, the rows' own first."""
    if lookahead is not None:
        try:
            return inverse_kinematics(machine, np.concatenate([tip, lookahead[0]]),
                                      np.concatenate([axis, lookahead[1]]), **options)
        except UnreachableError as exc:
            if exc.index < len(tip):
                raise
    return inverse_kinematics(machine, tip, axis, **options)


def _free_in_factor_order(machine: Machine, free: np.ndarray) -> np.ndarray:
    """Free mask (N, 2) of one branch reordered from joint order to (phi1, phi2) order."""
    f = _rotary_factor(machine)
    order = np.argsort((f.col1, f.col2))
    out = np.empty_like(free)
    out[:, order] = free
    return out


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (rad) shifted by whole turns into [-pi, pi] (faster than a floating modulo)."""
    return angle - TWO_PI * np.round(angle / TWO_PI)


def _fill_free(angles: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Hold free angles at the last determined value (the first determined one at the start)."""
    out = angles.copy()
    for j in range(angles.shape[1]):
        mask = free[:, j]
        if not mask.any():
            continue
        if mask.all():
            out[:, j] = 0.0
            continue
        idx = np.where(~mask, np.arange(len(mask)), 0)
        np.maximum.accumulate(idx, out=idx)
        first = int(np.argmax(~mask))
        idx[:first] = first
        out[:, j] = angles[idx, j]
    return out


def _branch_steps(angles: np.ndarray, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The branches (N, 2, 2) with their free angles held (:func:`_fill_free`), and per step from
    one sample to the next (N - 1) whether the nearer continuation swaps the two: the part of
    :func:`_continuous_branches` that every flip tried shares."""
    filled = np.stack([_fill_free(angles[:, b], free[:, b]) for b in range(2)], axis=1)
    prev, cur = filled[:-1], filled[1:]
    same = sum_rows(np.abs(wrap_angle(cur - prev)))
    swap = sum_rows(np.abs(wrap_angle(cur[:, ::-1] - prev)))
    return filled, swap < same


def _continuous_branches(angles: np.ndarray, free: np.ndarray, flip: int | None = None,
                         other_way: bool = False,
                         steps_of: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Relabel branches so each of the two stays continuous; then unwrap. Shape (N, 2, 2).
    ``flip``: the step (from sample ``flip`` to the next) whose choice is taken the other way;
    ``other_way``: a half turn of an axis at that step (the free axis onto the other solution)
    turns the other way round (+pi and -pi are the same step, not the same path in a range).
    ``steps_of``: :func:`_branch_steps` of these angles, where already computed."""
    filled, swapped = _branch_steps(angles, free) if steps_of is None else steps_of
    if len(filled) > 1:
        if flip is not None:
            swapped = swapped.copy()
            swapped[flip] = ~swapped[flip]
        parity = np.concatenate([[0], np.cumsum(swapped) % 2]).astype(bool)
        filled = np.where(parity[:, None, None], filled[:, ::-1], filled)
    steps = wrap_angle(np.diff(filled, axis=0))
    if flip is not None and other_way:
        turn = steps[flip]
        steps[flip] = np.where(np.abs(turn) > 0.5 * np.pi, turn - TWO_PI * np.sign(turn), turn)
    return np.concatenate([filled[:1], filled[:1] + np.cumsum(steps, axis=0)], axis=0)


def turns_into_range(lowest: float, highest: float, low: float, high: float, near: int) -> list[int]:
    """The whole turns k within 3 of ``near`` that put the span [lowest, highest] + 2 pi k (rad)
    inside [low, high] (to 1e-9 rad), nearest ``near`` first (then the lower)."""
    return [k for k in sorted(range(near - 3, near + 4), key=lambda k: (abs(k - near), k))
            if lowest + k * TWO_PI >= low - 1e-9 and highest + k * TWO_PI <= high + 1e-9]


def _shift_into_range(seq: np.ndarray, low: np.ndarray, high: np.ndarray, start: np.ndarray | None) -> np.ndarray:
    """Shift each unwrapped rotary angle by whole turns: inside its range, else nearest the start."""
    out = seq.copy()
    for j in range(seq.shape[1]):
        ref = 0.0 if start is None else start[j]
        k_near = int(np.round((ref - seq[0, j]) / TWO_PI))
        fits = turns_into_range(seq[:, j].min(), seq[:, j].max(), low[j], high[j], k_near) \
            if np.isfinite(low[j]) else []
        out[:, j] += (fits[0] if fits else k_near) * TWO_PI
    return out


def _rotate(axis: np.ndarray, cos: np.ndarray, sin: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rodrigues' formula applied to vectors: v (N, 3, or one (3,)) rotated about the unit
    ``axis`` by the angles whose cosines and sines are ``cos``, ``sin`` (N); (N, 3)."""
    nonzero = np.flatnonzero(axis)
    if len(nonzero) == 1:  # about a coordinate axis (most machines): two components turn
        i = int(nonzero[0])
        j, k = (i + 1) % 3, (i + 2) % 3
        sin = sin if axis[i] > 0 else -sin
        out = np.empty((len(cos), 3))
        out[:, i] = v[..., i]
        out[:, j] = cos * v[..., j] - sin * v[..., k]
        out[:, k] = sin * v[..., j] + cos * v[..., k]
        return out
    along = (v @ axis)[..., None] * axis
    return along + cos[:, None] * (v - along) + sin[:, None] * cross_rows(axis, v)


def _chain_affine(joints: list[tuple[int, Joint]], q: np.ndarray) -> tuple[list, np.ndarray, dict[int, np.ndarray]]:
    """A chain's pose with its linear joints at zero, and the translation per unit of each linear
    joint ((3,) before any rotary joint, else (N,3)): for fixed rotary angles the chain's
    translation is affine in the linear joints.
    The rotation is returned as its factors (axis, cos, sin), first applied last."""
    n = q.shape[0]
    rotations: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    trans = np.zeros((n, 3))
    columns = {}
    for col, joint in joints:
        axis = np.array(joint.axis)
        if joint.is_rotary:
            cos, sin = np.cos(q[:, col]), np.sin(q[:, col])
            origin = np.array(joint.origin)
            trans = trans + _apply(rotations, origin - _rotate(axis, cos, sin, origin))
            rotations.append((axis, cos, sin))
        else:
            columns[col] = axis if not rotations else _apply(rotations, axis)  # (3,): the same for every row
    return rotations, trans, columns


def _apply(rotations: list[tuple[np.ndarray, np.ndarray, np.ndarray]], v: np.ndarray) -> np.ndarray:
    """The product of ``rotations`` (factors as :func:`_chain_affine` returns them) applied to v."""
    for axis, cos, sin in reversed(rotations):
        v = _rotate(axis, cos, sin, v)
    return v


def _apply_inverse(rotations: list[tuple[np.ndarray, np.ndarray, np.ndarray]], v: np.ndarray) -> np.ndarray:
    """The inverse (transpose) of the product of ``rotations`` applied to v."""
    for axis, cos, sin in rotations:
        v = _rotate(axis, cos, -sin, v)
    return v


def _solve3(a: np.ndarray, b: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """x (N, 3) with x0 a + x1 b + x2 c = r per row (Cramer's rule on (N, 3) columns; a column
    given as one (3,) vector, as a linear joint before any rotary one is, is one for all rows)."""
    bc, ca, ab = cross_rows(b, c), cross_rows(c, a), cross_rows(a, b)
    det = row_dot(a, bc)
    out = np.empty(r.shape)
    out[:, 0], out[:, 1], out[:, 2] = row_dot(r, bc), row_dot(r, ca), row_dot(r, ab)
    out /= det[..., None] if np.ndim(det) else det
    return out


def linear_solve(machine: Machine, q: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """Linear joints that put the tool tip on ``tip`` given the rotary joints in ``q``.

    tip_w = R_w^T (t_tool - t_work) is affine in the linear joints for fixed rotary angles:
    one pass over both chains gives its offset and matrix, then a 3x3 solve per sample.
    """
    return by_chunks(lambda rows, tips: _linear_solve(machine, rows, tips), q, np.asarray(tip, dtype=float))


def linear_joints(machine: Machine, rotary: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """All joints (N, n_joints, mm and rad) from the rotary joints ``rotary`` (N, in joint
    order) and the tool tips ``tip`` (N, 3, mm): :func:`linear_solve` without a whole (N,
    n_joints) array to fill first (the inverse kinematics keeps only the rotary columns of
    the labellings it tries)."""
    rot = np.where(machine.rotary_mask)[0]

    def rows(part: np.ndarray, tips: np.ndarray) -> np.ndarray:
        q = np.zeros((len(part), len(machine.joints)))
        q[:, rot] = part
        return _linear_solve(machine, q, tips)

    return by_chunks(rows, rotary, np.asarray(tip, dtype=float))


def _linear_solve(machine: Machine, q: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """:func:`linear_solve` of the rows ``q`` and ``tip``."""
    tool, work = _chains(machine)
    _, trans_t, cols_t = _chain_affine(tool, q)
    rot_w, trans_w, cols_w = _chain_affine(work, q)
    lin = np.where(~machine.rotary_mask)[0]
    columns = [cols_t[c] if c in cols_t else -cols_w[c] for c in lin]  # base frame
    rhs = _apply(rot_w, tip) - (trans_t - trans_w)  # both sides in the base frame
    out = q.copy()
    out[:, lin] = _solve3(*columns, rhs)
    return out


def _bridge(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Replace each run of masked samples by the quintic that continues value, first and second
    difference of the samples on both sides (C2 across the run). A run at the start of the data
    is held at rest and ramps into the motion after it over its last ``BRIDGE_RAMP`` samples (at
    most), one at the end ramps to rest and is held: the free axis travels no further for a
    longer run (a slower feed)."""
    out = values.copy()
    n = len(values)
    for start, stop in true_runs(mask):
        left, right = start - 1, stop
        if left < 0 and right >= n:
            continue
        h = float(right - left)

        v0 = a0 = v1 = a1 = 0.0
        if 2 <= left < n and not mask[left - 1] and not mask[left - 2]:
            v0 = values[left] - values[left - 1]
            a0 = values[left] - 2 * values[left - 1] + values[left - 2]
        if 0 <= right and right + 2 < n and not mask[right + 1] and not mask[right + 2]:
            v1 = values[right + 1] - values[right]
            a1 = values[right + 2] - 2 * values[right + 1] + values[right]
        if left < 0:  # run at the start: held at rest, then a ramp into the motion after the run
            h = float(min(right - left, BRIDGE_RAMP))
            left, y1 = right - int(h), values[right]
            y0 = y1 - 0.5 * v1 * h
            out[start:max(left + 1, start)] = y0
        elif right >= n:  # run at the end: a ramp to rest, then held
            h = float(min(right - left, BRIDGE_RAMP))
            right, y0 = left + int(h), values[left]
            y1 = y0 + 0.5 * v0 * h
            out[min(right, stop):stop] = y1
        else:
            y0, y1 = values[left], values[right]
        start, stop = max(start, left + 1), min(stop, right)
        steps = np.arange(start, stop) - left  # samples after the one before the run
        turn = 2.0 * BRIDGE_TURN
        if max(abs(v0), abs(v1)) * h <= turn and max(abs(a0), abs(a1)) * h * h <= turn:
            out[start:stop] = _hermite5(steps / h, y0, v0 * h, a0 * h * h, y1, v1 * h, a1 * h * h)
            continue
        # a fast or accelerating free axis at an edge of a long run: one quintic continuing its
        # speed and acceleration across the whole run would wind it round many turns (the
        # acceleration's share grows with the run's length squared: a run of 83,000 samples on
        # the pole swung C by 380 deg). Each edge's motion comes to rest within BRIDGE_TURN
        # instead (over at most a third of the run), and a rest-to-rest quintic joins them
        ramp0 = min(h / 3.0, turn / max(abs(v0), 1e-300), np.sqrt(turn / max(abs(a0), 1e-300)))
        ramp1 = min(h / 3.0, turn / max(abs(v1), 1e-300), np.sqrt(turn / max(abs(a1), 1e-300)))
        rest0, rest1 = y0 + 0.5 * v0 * ramp0, y1 - 0.5 * v1 * ramp1
        first, middle = steps <= ramp0, (steps > ramp0) & (steps < h - ramp1)
        last = steps >= h - ramp1
        out[start:stop][first] = _hermite5(steps[first] / ramp0, y0, v0 * ramp0, a0 * ramp0**2, rest0, 0.0, 0.0)
        out[start:stop][middle] = _hermite5((steps[middle] - ramp0) / (h - ramp0 - ramp1), rest0, 0.0, 0.0,
                                            rest1, 0.0, 0.0)
        out[start:stop][last] = _hermite5((steps[last] - (h - ramp1)) / ramp1, rest1, 0.0, 0.0,
                                          y1, v1 * ramp1, a1 * ramp1**2)
    return out


def _bridge_along(values: np.ndarray, a: int, b: int, steps: np.ndarray) -> np.ndarray | None:
    """The (b - a) samples that replace [a, b) of ``values``: the quintic in the path parameter
    (the tool axis's path, ``steps`` (N) rad from each sample's predecessor) that continues
    value, first and second derivative with respect to it on both sides; None where the run has
    fewer than :data:`BRIDGE_STENCIL` (4) samples on a side. A quintic along the path, not in time, keeps the bridge's
    shape on the tool path when the feed changes, so the joint's speed follows the feed (the
    feed scaling's premise). Only the four samples on each side are read, and the path is summed
    from there: a stretch solved again on its own gives the same joints."""
    left, right = a - 1, b
    w = BRIDGE_STENCIL - 1  # samples beyond an edge in its polynomial
    if left < w or right + w >= len(values):
        return None
    along = np.concatenate([[0.0], np.cumsum(steps[left - w + 1:right + w + 1])])  # from sample left - w
    start, span = along[w], along[right - left + w] - along[w]
    if span <= 0:
        return None

    def slopes(edge: int, away: int) -> tuple[float, float]:
        """First and second derivative at ``edge`` of the cubic through it and the three samples
        beyond it (``away`` = -1 or +1): exact to O(h^3) and O(h^2), so the joins add no jerk
        spike at speed; zero where the path stands still there."""
        idx = edge + away * np.arange(4)
        x = along[idx - (left - w)] - along[edge - (left - w)]
        if np.min(np.abs(np.diff(x))) < 1e-12:
            return 0.0, 0.0
        y = values[idx]  # Newton's divided differences of the cubic, its derivatives at x[0] = 0
        f01, f12, f23 = (y[1] - y[0]) / x[1], (y[2] - y[1]) / (x[2] - x[1]), (y[3] - y[2]) / (x[3] - x[2])
        f012, f123 = (f12 - f01) / x[2], (f23 - f12) / (x[3] - x[1])
        f0123 = (f123 - f012) / x[3]
        return (float(f01 - x[1] * f012 + x[1] * x[2] * f0123),
                float(2.0 * f012 - 2.0 * (x[1] + x[2]) * f0123))

    v0, a0 = slopes(left, -1)
    v1, a1 = slopes(right, 1)
    u = (along[w + 1:b - left + w] - start) / span
    return _hermite5(u, values[left], v0 * span, a0 * span**2, values[right], v1 * span, a1 * span**2)


def _hermite5(s: np.ndarray, y0: float, d0: float, c0: float, y1: float, d1: float, c1: float) -> np.ndarray:
    """Quintic Hermite at s in [0, 1]: value, first and second derivative (per unit of s) y0, d0,
    c0 at s = 0 and y1, d1, c1 at s = 1."""
    # the same polynomial by its coefficients in s (Horner): no float powers of the whole array
    c3 = 10 * (y1 - y0) - 6 * d0 - 4 * d1 - 1.5 * c0 + 0.5 * c1
    c4 = -15 * (y1 - y0) + 8 * d0 + 7 * d1 + 1.5 * c0 - c1
    c5 = 6 * (y1 - y0) - 3 * d0 - 3 * d1 - 0.5 * c0 + 0.5 * c1
    return y0 + s * (d0 + s * (0.5 * c0 + s * (c3 + s * (c4 + s * c5))))


def bridge_reach(cone: float) -> float:
    """Angle (rad) from a singularity within which the free axis may be bridged for a ``cone``
    (see :func:`_bridge_singular_runs`): the joints of tool axes that come this near depend on
    samples beyond their own."""
    return BRIDGE_REACH[0] * cone


def _solve_other(machine: Machine, free_angle: np.ndarray, old_other: np.ndarray, target: np.ndarray,
                 first: bool) -> tuple[np.ndarray, np.ndarray]:
    """With the free rotary joint at ``free_angle`` (rad), the other rotary joint's angle that
    comes nearest the unit tool axes ``target`` (subproblem 1 on the projection), on the turn
    nearest ``old_other``, and the tool axis error (rad) that leaves."""
    f = _rotary_factor(machine)
    u_free, sign_free, u_other, sign_other = (f.u1, f.sign1, f.u2, f.sign2) if first else (f.u2, f.sign2, f.u1, f.sign1)
    p = np.broadcast_to(np.array(machine.tool_axis, dtype=float), target.shape)
    phi_free = sign_free * free_angle
    cos_free, sin_free = np.cos(phi_free), np.sin(phi_free)
    if first:  # q = R(u1, phi1) R(u2, phi2) p: rotate the target back by phi1, then solve phi2
        back = _rotate(u_free, cos_free, -sin_free, target)
        phi, _ = _rotation_angle(u_other, p, back)
        reached = _rotate(u_free, cos_free, sin_free, _rotate(u_other, np.cos(phi), np.sin(phi), p))
    else:  # q = R(u1, phi1) c with c = R(u2, phi2) p fixed: solve phi1
        c = _rotate(u_free, cos_free, sin_free, p)
        phi, _ = _rotation_angle(u_other, c, target)
        reached = _rotate(u_other, np.cos(phi), np.sin(phi), c)
    new = sign_other * phi
    error = np.arctan2(row_norm(cross_rows(reached, target)), row_dot(reached, target))
    return new + TWO_PI * np.round((old_other - new) / TWO_PI), error


@dataclass(frozen=True)
class _PoleApproach:
    """What :func:`_bridge_singular_runs` reads off the tool axes alone, the same for every
    labelling the inverse kinematics tries: the unit axes ``target`` (N, 3), and where the
    first factor's pole is bridged, the tool axes' ``distance`` from it (N, the sine of the
    angle), the masks ``levels`` within each of ``BRIDGE_REACH`` cones (none in the held
    samples), the path ``steps`` from each sample's predecessor (N, rad) and the ``rests``
    (N), runs of ``BRIDGE_REST`` samples or more standing on the pole."""

    target: np.ndarray
    distance: np.ndarray | None = None
    levels: tuple[np.ndarray, ...] = ()
    steps: np.ndarray | None = None
    rests: np.ndarray | None = None


def _pole_approach(machine: Machine, axis: np.ndarray, free: np.ndarray, cone: float, held: int) -> _PoleApproach:
    """:class:`_PoleApproach` of the tool axes ``axis`` (N, 3) with ``free`` (N, 2) the samples
    within ``cone`` rad of each factor's singularity and ``held`` samples fixed before."""
    target = unit_rows(axis)
    mask = free[:, 0]
    if cone <= 0 or mask.all():
        return _PoleApproach(target)
    u_free = _rotary_factor(machine).u1
    distance = row_norm(cross_rows(target, np.broadcast_to(u_free, target.shape)))
    levels = tuple(distance < np.sin(r * cone) for r in BRIDGE_REACH)
    for level in levels:
        level[:held] = False
    step = row_norm(np.diff(target, axis=0))
    steps = np.concatenate([step[:1], step])
    rests = np.zeros(len(target), dtype=bool)
    for a, b in true_runs(mask & (np.concatenate([[1.0], step]) < 1e-12)):
        rests[a:b] = b - a >= BRIDGE_REST
    return _PoleApproach(target, distance, levels, steps, rests)


def _bridge_singular_runs(machine: Machine, q: np.ndarray, approach: _PoleApproach, free: np.ndarray,
                          cone: float, held: int = 0,
                          other_branch: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Across each run of samples near a singularity, move the free rotary axis smoothly from
    its motion before the run to its motion after it, and set the other rotary axis to the angle
    that then comes nearest the wanted tool axis (subproblem 1 on the projection). ``q`` (N, 2):
    the rotary joints (rad) in joint order. Returns them bridged and the (N) mask of the samples
    whose joints depend on the run they are in.

    ``free`` (N, 2): samples within ``cone`` rad of a singularity of each factor; there the free
    axis is bridged in time (:func:`_bridge`) whatever the error (at most about twice the cone,
    far less where the path passes beside the pole). Beyond the cone the exact free angle turns
    at the tool axis's angular speed over its distance from the pole, fast at the cone's edge;
    so each run of tool axes within ``BRIDGE_REACH[0]`` cones is first bridged whole by a quintic
    along the tool axis's path (:func:`_bridge_along`), kept where the tool axis error it leaves
    is at most the cone at every sample; else its runs within the next reach are tried, down to
    the cone itself; a bridge whose free axis has a larger third difference over the run than
    the motion it replaces is not kept either (a run with a stop beside the pole on head-bc). Such
    a run may also end on the other solution (``other_branch``, (N, 2)
    rotary joints), continued from there on, where that turns the free axis less:
    a pass beside the pole nearer than the cone then keeps the free axis nearly still, the other
    tilting through zero. A turn at rest on the pole (the tool axis still within the cone for
    ``BRIDGE_REST`` samples or more), or a stop within ``STOP_NEAR`` cones of it where the free
    axis would turn over ``STOP_TURN`` along the path (which would follow the stop's deceleration),
    stays a bridge in time, turning while the tool axis stands. A run that continues the ``held``
    samples fixed before it (a planning window's seam) is bridged at its widest reach, as the
    window before it was, to the end that turns the free axis less. Only the first factor's
    distance from its pole varies with the tool axis. ``approach``: :func:`_pole_approach` of
    the tool axes with the same ``free``, ``cone`` and ``held``.
    """
    f = _rotary_factor(machine)
    rot_cols = [int(c) for c in np.where(machine.rotary_mask)[0]]
    col1, col2 = rot_cols.index(f.col1), rot_cols.index(f.col2)  # the factors' columns of q
    S = BRIDGE_STENCIL
    out = q.copy()
    # the solution followed (the other one after a run that switched) and the other one: the
    # callers' arrays, copied before a switch first changes them
    source, alternative, own = q, other_branch, False
    n = len(q)
    rot = [col1, col2]
    target = approach.target
    depends = free.any(axis=1)
    for k, (free_col, other_col, u_free, first) in enumerate(((col1, col2, f.u1, True),
                                                             (col2, col1, f.u2, False))):
        mask = free[:, k]
        if mask.all():  # nothing to bridge from: the free axis stays as filled; on the first factor's
            # pole the other reaches the wanted axis nearest from it, as a bridge would set it (a
            # window continuing these samples bridges them so: else the seam jumps)
            if first:
                out[:, other_col], _ = _solve_other(machine, out[:, free_col], out[:, other_col], target, first)
            continue
        levels: tuple[np.ndarray, ...] = ()
        rests = np.zeros(n, dtype=bool)
        steps = distance = np.zeros(n)
        if first and cone > 0:
            levels, rests, steps, distance = approach.levels, approach.rests, approach.steps, approach.distance
        reach = (levels[0] | mask) if levels else mask
        if not reach.any():
            continue
        depends |= reach

        def in_time(a: int, b: int) -> None:
            """The samples of [a, b) within the cone bridged in time (:func:`_bridge`)."""
            lo, hi = max(a - 3, 0), min(b + 3, n)  # all that _bridge reads around the run
            inner = np.zeros(hi - lo, dtype=bool)
            inner[a - lo:b - lo] = mask[a:b]
            if inner.any():
                rows = lo + np.flatnonzero(inner)
                out[rows, free_col] = _bridge(source[lo:hi, free_col], inner)[inner]
                out[rows, other_col], _ = _solve_other(machine, out[rows, free_col], out[rows, other_col],
                                                       target[rows], first)

        def along_path(a: int, b: int, level: int) -> None:
            """[a, b) bridged along the path (on this solution or onto the other one), else its
            runs within the next reach, down to the cone, bridged in time."""
            nonlocal source, alternative, own
            if level == len(levels) or rests[a:b].any():
                in_time(a, b)
                return
            ends = []
            if S <= a and b + S <= n:  # the stencil fits: this solution, and the other one from b on
                ends.append((False, source[b:b + S, free_col], 0.0))
                if alternative is not None:
                    turns = np.round((source[a - 1, rot] - alternative[b, rot]) / TWO_PI)
                    ends.append((True, alternative[b:b + S, free_col] + TWO_PI * turns[rot.index(free_col)], turns))
            tried = []
            for switch, after, turns in ends:
                # the free axis over [a - S, b + S): the samples before, the bridge, those after
                stencil = np.concatenate([source[a - S:a, free_col], np.zeros(b - a), after])
                bridged = _bridge_along(stencil, S, S + b - a, steps[a - S:b + S])
                if bridged is None:
                    continue
                stencil[S:S + b - a] = bridged
                other, error = _solve_other(machine, bridged, out[a:b, other_col], target[a:b], first)
                travel = float(np.abs(np.diff(stencil[S - 1:S + b - a + 1])).sum())
                if error.max() <= cone or (a == held > 0 and level == 0):
                    tried.append((travel, switch, bridged, other, turns, stencil))
            best = min(tried, key=lambda t: t[0]) if tried else None  # the one that turns the free axis least
            if best is not None and not a == held > 0:  # kept only where smoother than the motion it replaces
                smoothest = np.abs(np.diff(source[a - 3:b + 3, free_col], 3)).max()
                if np.abs(np.diff(best[5][S - 3:S + b - a + 3], 3)).max() > smoothest:
                    best = None
            slowest = a + int(np.argmin(steps[a:b]))
            if steps[slowest] < STOP_SHARE * steps[a:b].max() and distance[slowest] < np.sin(STOP_NEAR * cone) \
                    and (best is None or best[0] > STOP_TURN):
                # the tool axis stops at the pole and the free axis must turn: a turn along the path
                # would follow the stop's deceleration (its jerk), one in time uses the stop
                in_time(a, b)
                return
            if best is None:
                within = levels[level + 1] if level + 1 < len(levels) else mask
                for c, d in true_runs(within[a:b]):
                    along_path(a + c, a + d, level + 1)
                return
            _, switch, bridged, other, turns, _ = best
            out[a:b, free_col], out[a:b, other_col] = bridged, other
            if switch:  # from here on the other solution is followed, and this one is the alternative
                if not own:
                    source, alternative, own = source.copy(), alternative.copy(), True
                shifted = alternative[b:, rot] + TWO_PI * turns
                alternative[b:, rot] = source[b:, rot]
                source[b:, rot] = out[b:, rot] = shifted

        for a, b in true_runs(reach):
            along_path(a, b, 0) if levels else in_time(a, b)
    return out, depends


def _range_excess(machine: Machine, q: np.ndarray, columns: list[int] | None = None) -> float:
    """The farthest any joint of ``q`` (N, the joints ``columns``) lies past its range (rad, mm),
    0 within the 1e-9 of rounding: an axis programmed at the end of its range is not pushed onto
    the other solution, far from the programmed start, by 1e-14 rad."""
    low, high = machine.ranges()
    if columns is not None:
        low, high = low[columns], high[columns]
    if len(q) == 0:
        return 0.0
    # max(q - high, low - q) taken from each column's extremes: the same numbers (a subtraction
    # is monotonic in each operand) without (N, n) temporaries, column by column (numpy reduces
    # an (N, n) array over its first axis several times slower)
    excess = max(max(float(q[:, c].max()) - high[c], low[c] - float(q[:, c].min())) for c in range(q.shape[1]))
    return excess if excess > 1e-9 else 0.0


def jump_from_history(machine: Machine, joints: np.ndarray, history: np.ndarray | None) -> tuple[int, float] | None:
    """The rotary joint (its column) that steps over ``HISTORY_JUMP`` rad from the last row of
    ``history`` to the first new row of ``joints`` (as :func:`inverse_kinematics` returns them
    after that history: a change of solution or turn no motion can make in one tick), and its
    step (rad); None where the motion goes on from the history."""
    h = 0 if history is None else len(history)
    if not 0 < h < len(joints):
        return None
    rot = np.where(machine.rotary_mask)[0]
    step = np.abs(joints[h, rot] - joints[h - 1, rot])
    if step.sum() <= HISTORY_JUMP:
        return None
    worst = int(np.argmax(step))
    return int(rot[worst]), float(step[worst])


def _surely_after(rotary_key: tuple, key: tuple | None) -> bool:
    """Whether a labelling whose rotary joints have the key ``rotary_key`` (past range, jump,
    excess, distance from home, jump size) comes after the solution key ``key`` of
    :func:`inverse_kinematics` (past range, jump, excess of all joints, ...) whatever its
    linear joints: their excess only adds to the rotary joints'."""
    if key is None or not rotary_key[0]:
        return False
    if not key[0]:
        return True
    return rotary_key[1] > key[1] or (rotary_key[1] == key[1] and rotary_key[2] > key[2])


FLIP_TRIES = 8  # singularities passed whose other way round is tried where no labelling keeps in range


def inverse_kinematics(machine: Machine, tip: np.ndarray, axis: np.ndarray,
                       start: np.ndarray | None = None, singular_cone: float = 0.0,
                       history: np.ndarray | None = None, return_bridged: bool = False):
    """Joint values (N,5, mm and rad) for tool tips ``tip`` and tool axes ``axis`` (N,3 each).

    The samples are taken as one continuous motion: of the two solutions, the one that stays
    inside the joint ranges and starts nearest ``start`` (or home) is followed; it may cross to
    the other solution at a singularity, where the free rotary axis is held where it was.
    Endless rotary axes wind freely; limited ones are shifted by whole turns into range.
    Within ``singular_cone`` rad of a singularity the free axis is bridged smoothly (see
    :func:`_bridge_singular_runs`): the tool axis may then deviate by up to about twice the cone;
    within :func:`bridge_reach` of it, where a wider bridge is kept, by at most the cone.
    ``history`` (h, 5): joints already taken for the first h samples; they are kept exactly and
    the motion continues from them (``start`` is then ``history[0]``). ``return_bridged`` also
    returns the (N) mask of bridged samples. After a history, a solution that jumps from it
    (see :func:`jump_from_history`) is returned only where none goes on from it within the ranges.
    Raises :class:`UnreachableError` for a tool axis no rotary setting gives.
    """
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    axis = np.atleast_2d(np.asarray(axis, dtype=float))
    angles, free, unreachable = rotary_solutions(machine, axis, singular_cone)
    rot = np.where(machine.rotary_mask)[0]
    h = 0 if history is None else len(history)
    if h:
        history = np.asarray(history, dtype=float)
        start = history[0]
        angles[:h] = wrap_angle(history[:, rot])[:, None, :]
        free[:h] = False
        unreachable[:h] = False
    if unreachable.any():
        i = int(np.argmax(unreachable))
        raise UnreachableError(f"tool axis {np.round(axis[i], 6).tolist()} is outside the reach of the rotary axes", i)
    low, high = machine.ranges()
    home = np.zeros(len(machine.joints)) if start is None else np.asarray(start)
    ref = None if start is None else np.asarray(start)[rot]
    free_order = _free_in_factor_order(machine, free[:, 0])
    approach = _pole_approach(machine, axis, free_order, singular_cone, h) if singular_cone > 0 else None

    def solve(branches: np.ndarray, cross: bool = True,
              beat: tuple | None = None) -> tuple[np.ndarray, np.ndarray, tuple] | None:
        """The better labelling of ``branches`` (N, 2, 2), its bridged mask and its key; ``cross``:
        a bridge may end on the other solution (see :func:`_bridge_singular_runs`). With ``beat``
        (the best key so far) a labelling that cannot come before it is not solved for its
        linear joints (None where neither can)."""
        bridged = np.zeros(len(tip), dtype=bool)
        candidates = []
        # each solution in range: its rotary joints (N, 2) only, until its linear joints are solved
        labelled = [_shift_into_range(branches[:, b], low[rot], high[rot], ref) for b in range(2)]
        for b in range(2):
            q = labelled[b]
            if singular_cone > 0:
                q, bridged = _bridge_singular_runs(machine, q, approach, free_order, singular_cone, h,
                                                   labelled[1 - b] if cross else None)
            if h:
                q[:h] = history[:, rot]
            rot_excess = _range_excess(machine, q, rot)
            # after a history both labels share it: the branch that continues it has no jump
            jump = float(np.abs(q[h] - q[h - 1]).sum()) if 0 < h < len(q) else 0.0
            candidates.append(((rot_excess > 0.0, jump > HISTORY_JUMP, rot_excess,
                                float(np.abs(q[0] - home[rot]).sum()), jump), q, bridged))
        del labelled  # (the bridged candidates are new arrays: these need not outlive their linear joints' solve)
        candidates.sort(key=lambda c: c[0])
        best = None
        for rotary_key, q, bridged in candidates:
            if _surely_after(rotary_key, best[2] if best is not None else beat):
                continue
            q = linear_joints(machine, q, tip)
            if h:
                q[:h] = history
            excess = _range_excess(machine, q)
            key = (excess > 0.0, rotary_key[1], excess, rotary_key[3], rotary_key[4])
            if best is None or key < best[2]:
                best = (q, bridged, key)
            if excess == 0.0:  # in range and first by the rotary key: the other cannot beat it
                break
        return best

    def settled(key: tuple) -> bool:
        """In range, and (after a history) going on from it without a jump no motion can make."""
        return not key[0] and not (h and key[1])

    steps_of = _branch_steps(angles, free)
    best, bridged, key = solve(_continuous_branches(angles, free, steps_of=steps_of))
    if not settled(key):
        # out of range on both labellings, or in range only on the one that jumps from the
        # history: where the motion passed a singularity (the free axis held, then the nearer
        # solution taken on, or a bridge ending on the other solution), the other way round
        # there may keep in range (the free axis swinging round instead of crossing over, with
        # a range on one side only: trunnion-ac's A, -30..120 deg)
        held = any_rows(free)
        steps = [None] + [int(i) for i in np.flatnonzero(held[:-1] & ~held[1:])[:FLIP_TRIES]]
        tries = [(c, i, False) for c in (True, False) for i in steps][1:] + \
            [(c, i, True) for c in (True, False) for i in steps[1:]]
        for cross, step, other_way in tries:
            tried = solve(_continuous_branches(angles, free, step, other_way, steps_of), cross, key)
            if tried is None:
                continue
            q, b, k = tried
            if k < key:
                best, bridged, key = q, b, k
            if settled(key):
                break
    return (best, bridged) if return_bridged else best
