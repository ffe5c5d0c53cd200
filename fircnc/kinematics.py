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

_SINGULAR = 1e-9
TWO_PI = 2.0 * np.pi


class UnreachableError(ValueError):
    """No joint values reach the pose of sample ``index``."""

    def __init__(self, message: str, index: int) -> None:
        super().__init__(message)
        self.index = index


def rotation_matrices(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: (N, 3, 3) rotations by ``angle`` (rad, shape N) about unit ``axis``."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s = np.sin(angle)[:, None, None]
    c = np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _chain_pose(joints: list[tuple[int, Joint]], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (N,3,3) and translation (N,3) of a chain's product of exponentials."""
    n = q.shape[0]
    rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    trans = np.zeros((n, 3))
    for col, joint in joints:
        axis = np.array(joint.axis)
        if joint.is_rotary:
            r = rotation_matrices(axis, q[:, col])
            local_t = np.array(joint.origin) - r @ np.array(joint.origin)
            trans = trans + np.einsum("nij,nj->ni", rot, local_t)
            rot = rot @ r
        else:
            trans = trans + np.einsum("nij,j->ni", rot, axis) * q[:, col:col + 1]
    return rot, trans


def forward_kinematics(machine: Machine, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tool tip (N,3, mm) and unit tool axis (N,3) in the workpiece frame for joints ``q`` (N,5).

    ``q`` is in internal units (mm, rad), columns in ``machine.joints`` order.
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    tool = [(i, j) for i, j in enumerate(machine.joints) if j.chain == "tool"]
    work = [(i, j) for i, j in enumerate(machine.joints) if j.chain == "workpiece"]
    rot_t, trans_t = _chain_pose(tool, q)
    rot_w, trans_w = _chain_pose(work, q)
    tip = np.einsum("nji,nj->ni", rot_w, trans_t - trans_w)
    axis = np.einsum("nji,nj->ni", rot_w, rot_t @ np.array(machine.tool_axis))
    return tip, axis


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


def _rotation_angle(u: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Paden-Kahan subproblem 1: angle (N) rotating x onto y about u; and where it is free."""
    xp = x - np.outer(x @ u, u)
    yp = y - np.outer(y @ u, u)
    free = np.linalg.norm(xp, axis=1) < _SINGULAR
    angle = np.arctan2(np.cross(xp, yp) @ u, np.einsum("ni,ni->n", xp, yp))
    return angle, free


def rotary_solutions(machine: Machine, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Both rotary solutions for tool axes ``axis`` (N,3, workpiece frame).

    Paden-Kahan subproblem 2 (any pair of non-parallel axes, so non-orthogonal heads work).
    Returns angles (N, 2 branches, 2 rotary joints) in (-pi, pi], a mask (N, 2 branches,
    2 joints) of angles that are free (singularity), and a mask (N) of unreachable axes.
    """
    f = _rotary_factor(machine)
    p = np.array(machine.tool_axis)
    q = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    u12 = float(f.u1 @ f.u2)
    cross = np.cross(f.u1, f.u2)
    denom = u12 * u12 - 1.0
    alpha = (u12 * (f.u2 @ p) - q @ f.u1) / denom
    beta = (u12 * (q @ f.u1) - f.u2 @ p) / denom
    gamma2 = (1.0 - alpha**2 - beta**2 - 2.0 * alpha * beta * u12) / (cross @ cross)
    unreachable = gamma2 < -1e-9
    gamma = np.sqrt(np.maximum(gamma2, 0.0))
    angles = np.zeros((len(q), 2, 2))
    free = np.zeros((len(q), 2, 2), dtype=bool)
    cols = (f.col1, f.col2)
    order = np.argsort(cols)  # output columns in joint order
    for b, sign in enumerate((1.0, -1.0)):
        c = np.outer(alpha, f.u1) + np.outer(beta, f.u2) + np.outer(sign * gamma, cross)
        phi2, free2 = _rotation_angle(f.u2, np.broadcast_to(p, c.shape), c)
        phi1, free1 = _rotation_angle(f.u1, c, q)
        theta = np.stack([f.sign1 * phi1, f.sign2 * phi2], axis=1)
        frees = np.stack([free1, free2], axis=1)
        angles[:, b] = theta[:, order]
        free[:, b] = frees[:, order]
    return angles, free, unreachable


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % TWO_PI - np.pi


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


def _continuous_branches(angles: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Relabel branches so each of the two stays continuous; then unwrap. Shape (N, 2, 2)."""
    filled = np.stack([_fill_free(angles[:, b], free[:, b]) for b in range(2)], axis=1)
    if len(filled) > 1:
        prev, cur = filled[:-1], filled[1:]
        same = np.abs(_wrap(cur - prev)).sum(axis=(1, 2))
        swap = np.abs(_wrap(cur[:, ::-1] - prev)).sum(axis=(1, 2))
        parity = np.concatenate([[0], np.cumsum(swap < same) % 2])
        take = np.stack([parity, 1 - parity], axis=1)
        filled = np.take_along_axis(filled, take[:, :, None], axis=1)
    steps = _wrap(np.diff(filled, axis=0))
    return np.concatenate([filled[:1], filled[:1] + np.cumsum(steps, axis=0)], axis=0)


def _shift_into_range(seq: np.ndarray, low: np.ndarray, high: np.ndarray, start: np.ndarray | None) -> np.ndarray:
    """Shift each unwrapped rotary angle by whole turns: inside its range, else nearest the start."""
    out = seq.copy()
    for j in range(seq.shape[1]):
        ref = 0.0 if start is None else start[j]
        k_near = np.round((ref - seq[0, j]) / TWO_PI)
        best = k_near
        if np.isfinite(low[j]):
            candidates = [k for k in range(int(k_near) - 3, int(k_near) + 4)
                          if seq[:, j].min() + k * TWO_PI >= low[j] - 1e-9
                          and seq[:, j].max() + k * TWO_PI <= high[j] + 1e-9]
            if candidates:
                best = min(candidates, key=lambda k: abs(k - k_near))
        out[:, j] += best * TWO_PI
    return out


def _linear_solve(machine: Machine, q: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """Linear joints that put the tool tip on ``tip`` given the rotary joints in ``q``.

    For fixed rotary angles the tip in the workpiece frame is affine in the linear joints,
    so three unit probes give the matrix of a 3x3 linear solve per sample.
    """
    lin = np.where(~machine.rotary_mask)[0]
    base = q.copy()
    base[:, lin] = 0.0
    origin, _ = forward_kinematics(machine, base)
    columns = []
    for col in lin:
        probe = base.copy()
        probe[:, col] = 1.0
        columns.append(forward_kinematics(machine, probe)[0] - origin)
    matrix = np.stack(columns, axis=2)
    out = q.copy()
    out[:, lin] = np.linalg.solve(matrix, (tip - origin)[:, :, None])[:, :, 0]
    return out


def inverse_kinematics(machine: Machine, tip: np.ndarray, axis: np.ndarray,
                       start: np.ndarray | None = None) -> np.ndarray:
    """Joint values (N,5, mm and rad) for tool tips ``tip`` and tool axes ``axis`` (N,3 each).

    The samples are taken as one continuous motion: of the two solutions, the one that stays
    inside the joint ranges and starts nearest ``start`` (or home) is followed; it may cross to
    the other solution at a singularity, where the free rotary axis is held where it was.
    Endless rotary axes wind freely; limited ones are shifted by whole turns into range.
    Raises :class:`UnreachableError` for a tool axis no rotary setting gives.
    """
    tip = np.atleast_2d(np.asarray(tip, dtype=float))
    axis = np.atleast_2d(np.asarray(axis, dtype=float))
    angles, free, unreachable = rotary_solutions(machine, axis)
    if unreachable.any():
        i = int(np.argmax(unreachable))
        raise UnreachableError(f"tool axis {np.round(axis[i], 6).tolist()} is outside the reach of the rotary axes", i)
    branches = _continuous_branches(angles, free)
    rot = np.where(machine.rotary_mask)[0]
    low, high = machine.ranges()
    best, best_key = None, None
    for b in range(2):
        q = np.zeros((len(tip), len(machine.joints)))
        ref = None if start is None else np.asarray(start)[rot]
        q[:, rot] = _shift_into_range(branches[:, b], low[rot], high[rot], ref)
        q = _linear_solve(machine, q, tip)
        excess = (np.maximum(low - q, 0) + np.maximum(q - high, 0)).max()
        home = np.zeros(len(machine.joints)) if start is None else np.asarray(start)
        key = (excess > 1e-9, excess, float(np.abs(q[0, rot] - home[rot]).sum()))
        if best_key is None or key < best_key:
            best, best_key = q, key
    return best
