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


def brute_force_axis_deviation(tip: np.ndarray, axis: np.ndarray, way_tip: np.ndarray, way_axis: np.ndarray) -> np.ndarray:
    """Angle (rad) of every sample's tool axis to the programmed axis at the nearest point of the
    whole programmed polyline: along a move the programmed axis is (1 - s) O_k + s O_k+1 at the
    tip's fraction s (P and Q move in step). Ties for the nearest point take the better angle."""
    unit = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    best_d = np.full(len(tip), np.inf)
    best_a = np.full(len(tip), np.inf)
    for a, b, oa, ob in zip(way_tip[:-1], way_tip[1:], way_axis[:-1], way_axis[1:]):
        d = b - a
        l2 = d @ d
        s = np.clip(((tip - a) @ d) / l2, 0, 1) if l2 > 0 else np.zeros(len(tip))
        dist = np.linalg.norm(tip - (a + s[:, None] * d), axis=1)
        want = (1 - s)[:, None] * oa + s[:, None] * ob
        want /= np.linalg.norm(want, axis=1, keepdims=True)
        angle = np.arccos(np.clip(np.einsum("ni,ni->n", unit, want), -1.0, 1.0))
        tie = np.abs(dist - best_d) <= 1e-9
        best_a = np.where(dist < best_d - 1e-9, angle, np.where(tie, np.minimum(best_a, angle), best_a))
        best_d = np.minimum(best_d, dist)
    return best_a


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
