"""Shared fixtures: bundled machines and samples, and an independent brute-force checker."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from fircnc.machine import MACHINES_DIR, machine_from_dict

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
MACHINE_FILES = sorted(MACHINES_DIR.glob("*.yaml"))
GOOD_SAMPLES = sorted(p for p in SAMPLES.glob("*.nc") if not p.stem.endswith("_fails"))


def machine_dict(name: str) -> dict:
    return yaml.safe_load((MACHINES_DIR / f"{name}.yaml").read_text())


def unlimited(name: str = "trunnion-ac"):
    """A bundled machine whose joint limits never bind (x 1e6)."""
    data = copy.deepcopy(machine_dict(name))
    for lim in data["joints"].values():
        for key in ("velocity", "acceleration", "jerk"):
            lim[key] *= 1e6
    return machine_from_dict(data, where=f"{name}-unlimited")


def write_program(tmp_path: Path, text: str, name: str = "part.nc") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def brute_force_tip_deviation(tip: np.ndarray, way_tip: np.ndarray) -> np.ndarray:
    """Distance of every sample to the whole programmed polyline (every segment, no shortcuts)."""
    best = np.full(len(tip), np.inf)
    for a, b in zip(way_tip[:-1], way_tip[1:]):
        d = b - a
        l2 = d @ d
        s = np.clip(((tip - a) @ d) / l2, 0, 1) if l2 > 0 else np.zeros(len(tip))
        best = np.minimum(best, np.linalg.norm(tip - (a + s[:, None] * d), axis=1))
    return best


def brute_force_axis_deviation(tip: np.ndarray, axis: np.ndarray, way_tip: np.ndarray, way_axis: np.ndarray,
                               band: float) -> np.ndarray:
    """Angle (rad) of each sample's tool axis to the programmed one, along the best monotone
    matching of the samples to the moves: sample i is matched to a move k_i whose segment lies
    within ``band`` mm (the position tolerance) of its tool tip, k_i never decreasing (the tool
    does not go back along the program), and the programmed axis is (1 - s) O_k + s O_k+1 at the
    tip's fraction s of that move (P and Q move in step; for an orientation-only move, whose Q
    runs on a chord so that its axis runs on the great-circle arc, the nearest axis of that arc). Of all such matchings the one with the smallest worst angle is taken (dynamic
    programming over samples x moves), so a path that comes back near itself with another tool
    axis is judged against the part being cut, not the nearest point of the whole polyline. From
    the first sample that no matching reaches on, inf."""
    unit = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    cost = np.empty((len(tip), len(way_tip) - 1))
    for k in range(len(way_tip) - 1):
        a, b = way_tip[k], way_tip[k + 1]
        d = b - a
        l2 = d @ d
        if l2 > 0:
            s = np.clip(((tip - a) @ d) / l2, 0, 1)
            want = (1 - s)[:, None] * way_axis[k] + s[:, None] * way_axis[k + 1]
        else:  # a turn in place: the nearest axis of the arc it programs, v(phi) = O0 cos phi + w sin phi
            s = np.zeros(len(tip))
            o0, o1 = way_axis[k] / np.linalg.norm(way_axis[k]), way_axis[k + 1] / np.linalg.norm(way_axis[k + 1])
            w = o1 - (o1 @ o0) * o0
            span = np.arctan2(np.linalg.norm(w), o1 @ o0)
            w = w / max(np.linalg.norm(w), 1e-300)
            phi = np.clip(np.arctan2(unit @ w, unit @ o0), 0.0, span)  # maximises unit . v(phi) inside the arc
            want = np.cos(phi)[:, None] * o0 + np.sin(phi)[:, None] * w
        dist = np.linalg.norm(tip - (a + s[:, None] * d), axis=1)

        def angle_to(v):
            v = v / np.linalg.norm(v, axis=-1, keepdims=True)
            return np.arctan2(np.linalg.norm(np.cross(unit, v), axis=1), unit @ v if v.ndim == 1 else
                              np.einsum("ni,ni->n", unit, v))

        angle = angle_to(want)
        if l2 == 0:  # beyond the arc's ends the nearer end (clipping picks the end on the near side of phi only)
            angle = np.minimum(angle, np.minimum(angle_to(way_axis[k]), angle_to(way_axis[k + 1])))
        cost[:, k] = np.where(dist <= band + 1e-9, angle, np.inf)
    # worst[i, k]: the smallest worst angle of samples 0..i over matchings ending at move k
    worst = np.empty_like(cost)
    worst[0] = cost[0]
    for i in range(1, len(tip)):
        worst[i] = np.maximum(cost[i], np.minimum.accumulate(worst[i - 1]))
    out = np.full(len(tip), np.inf)
    matched = np.isfinite(worst).any(axis=1)
    end = len(tip) if matched.all() else int(np.argmin(matched))  # from here on no matching exists
    if end == 0:
        return out
    k = int(np.argmin(worst[end - 1]))
    for i in range(end - 1, -1, -1):
        out[i] = cost[i, k]
        if i:
            k = int(np.argmin(worst[i - 1, :k + 1]))
    return out


def assert_within_bounds(traj, program, machine, options) -> None:
    """Every sample of ``traj`` within the joint limits (finite differences) and the tolerances
    (brute force against the programmed polyline); the tolerances are the loosest in effect."""
    tol_p = np.nanmax(np.append(program.position_tolerance, options.position_tolerance))
    tol_o = np.nanmax(np.append(program.orientation_tolerance, options.orientation_tolerance))
    assert fd_ratios(traj.joints * machine.user_scale, options.servo_rate, machine).max() <= 1.0 + 1e-6
    low, high = machine.ranges()
    assert ((traj.joints >= low - 1e-9) & (traj.joints <= high + 1e-9)).all()
    assert brute_force_tip_deviation(traj.tip, program.tip).max() <= tol_p + 1e-9
    # the moves a sample may be matched to for its axis: within twice the tolerance (at its edge
    # the nearest move of a tight zigzag of short moves can step back one while the path stays in)
    axis_error = brute_force_axis_deviation(traj.tip, traj.axis, program.tip, program.axis, 2.0 * tol_p)
    assert axis_error.max() <= tol_o + 1e-6, axis_error.max()


def fd_ratios(joints_user: np.ndarray, rate: float, machine) -> np.ndarray:
    """Peak |v|, |a|, |j| over limit per joint, from finite differences of user-unit joints."""
    limits = machine.limit_table() * machine.user_scale[:, None]
    out = []
    d = joints_user
    for order in range(3):
        d = np.diff(d, axis=0)
        out.append(np.abs(d * rate ** (order + 1)).max(axis=0) / limits[:, order])
    return np.array(out)


@pytest.fixture(scope="session")
def ac_machine():
    from fircnc.machine import load_machine

    return load_machine("trunnion-ac")
