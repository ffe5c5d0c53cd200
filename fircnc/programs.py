"""Synthetic CAM-like programs (G-code text) for samples, tests and benchmarks. No I/O.

Each generator returns the lines of a program: tool tip X Y Z (mm) and tool vector I J K.
"""

from __future__ import annotations

import numpy as np


def _fmt(v: float) -> str:
    text = f"{v:.4f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def moves_to_gcode(tip: np.ndarray, axis: np.ndarray, feed_mm_min: float, header: list[str] | None = None,
                   rapid_first: bool = True) -> list[str]:
    """G-code lines for a polyline of tool tips and tool axes (one G1 block per waypoint)."""
    axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    lines = list(header or []) + ["G21 G90 G94 G17 G40 G49 G80"]
    first = f"X{_fmt(tip[0, 0])} Y{_fmt(tip[0, 1])} Z{_fmt(tip[0, 2])} " \
            f"I{axis[0, 0]:.6f} J{axis[0, 1]:.6f} K{axis[0, 2]:.6f}"
    lines.append(("G0 " if rapid_first else f"G1 F{feed_mm_min:g} ") + first)
    lines.append(f"G1 F{feed_mm_min:g}" if rapid_first else "")
    for p, o in zip(tip[1:], axis[1:]):
        lines.append(f"X{_fmt(p[0])} Y{_fmt(p[1])} Z{_fmt(p[2])} I{o[0]:.6f} J{o[1]:.6f} K{o[2]:.6f}")
    lines.append("M30")
    return [line for line in lines if line]


def wavy_raster(moves: int, step: float = 0.5, width: float = 60.0, pitch: float = 2.0,
                amplitude: float = 3.0, tilt: float = 0.25, rows: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """A wavy raster of ``moves`` short moves (``step`` mm) with a tilting tool axis.

    Passes of ``width`` mm along X, stepping over by ``pitch`` mm in Y; Z follows a sine surface
    and the tool axis leans along the surface normal by up to ``tilt`` rad. After ``rows`` passes
    the step-over turns back (the raster folds over itself), so a program of any length stays
    within ``rows * pitch`` mm of Y = 0 and inside the machine's travel.
    """
    per_pass = max(int(width / step), 2)
    i = np.arange(moves + 1)
    row = i // per_pass
    s = (i % per_pass) * step
    x = np.where(row % 2 == 0, s, width - s)
    fold = row % (2 * rows)
    y = np.where(fold <= rows, fold, 2 * rows - fold) * pitch
    z = amplitude * np.sin(2 * np.pi * x / 40.0) * np.cos(2 * np.pi * y / 50.0)
    dzdx = amplitude * 2 * np.pi / 40.0 * np.cos(2 * np.pi * x / 40.0) * np.cos(2 * np.pi * y / 50.0)
    lean = np.clip(-dzdx, -1, 1) * tilt
    axis = np.column_stack([np.sin(lean), 0.1 * np.sin(2 * np.pi * y / 50.0), np.cos(lean)])
    return np.column_stack([x, y, z]), axis


def swarf_ruled(moves: int = 240, length: float = 80.0, height: float = 20.0, twist: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """Flank milling of a twisted ruled surface: the tool lies along the rulings.

    The bottom rail is a wave of ``length`` mm; the ruling leans from -twist to +twist rad.
    Segment lengths vary between about 0.2 and 0.5 mm (denser where the wall curves).
    """
    u = np.linspace(0, 1, 4000)
    x = length * u
    y = 6.0 * np.sin(2 * np.pi * u * 1.5)
    curvature = np.abs(np.gradient(np.gradient(y, x), x))
    density = 1.0 + 1.5 * curvature / curvature.max()
    cum = np.concatenate([[0], np.cumsum(density[1:] * np.hypot(np.diff(x), np.diff(y)))])
    pick = np.interp(np.linspace(0, cum[-1], moves + 1), cum, np.arange(len(u)))
    ui = np.interp(pick, np.arange(len(u)), u)
    xb, yb = length * ui, 6.0 * np.sin(2 * np.pi * ui * 1.5)
    lean = twist * (2 * ui - 1)
    axis = np.column_stack([np.sin(lean) * 0.3, np.sin(lean), np.cos(lean)])
    return np.column_stack([xb, yb, np.full_like(xb, -height)]), axis


def spiral(moves: int = 600, step: float = 0.1, radius: float = 8.0, tilt: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """A dense spiral of ``step`` mm moves with the tool axis precessing around the vertical."""
    arc = np.arange(moves + 1) * step
    r = radius * (1.0 - 0.5 * arc / arc[-1])
    phi = np.cumsum(np.concatenate([[0], step / r[:-1]]))
    tip = np.column_stack([r * np.cos(phi), r * np.sin(phi), -0.02 * arc])
    axis = np.column_stack([tilt * np.cos(phi), tilt * np.sin(phi), np.ones_like(phi)])
    return tip, axis


def zigzag_3p2(step: float, levels: int = 3, rows: int = 20, width: float = 30.0, pitch: float = 1.0,
               depth: float = 1.0, tilt: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """A 3+2 zigzag pocket as CAM writes it with a point spacing: ``levels`` levels ``depth`` mm
    apart of ``rows`` rows of ``width`` mm along X in moves of ``step`` mm, ``pitch`` mm apart in
    Y, the tool axis fixed at ``tilt`` rad about X."""
    per_row = max(int(round(width / step)), 1)
    xs = np.linspace(0.0, width, per_row + 1)
    tip = []
    for level in range(levels):
        for row in range(rows):
            x = xs if row % 2 == 0 else xs[::-1]
            tip.append(np.column_stack([x, np.full_like(x, row * pitch), np.full_like(x, -level * depth)]))
    tip = np.vstack(tip)
    axis = np.tile([0.0, np.sin(tilt), np.cos(tilt)], (len(tip), 1))
    return tip, axis


def dome_flip_pass(feed_mm_min: float, shift: float = 0.0, radius: float = 40.0, half_width: float = 5.0,
                   step: float = 0.5) -> list[str]:
    """G-code lines of a pass over the top of a dome (``radius`` mm) in ``step`` mm steps along X,
    the tool on the surface normal, posted as a post posts a B/C machine: B the tilt (never
    negative), C the azimuth kept continuous, so C flips by 180 deg in the step that leaves the
    top (or passes beside it, the steps ``shift`` mm off a grid through it)."""
    lines = ["G21 G90 G94"]
    c_prev = None
    for k, x in enumerate(np.arange(-half_width + shift, half_width + 1e-9, step)):
        z = float(np.sqrt(radius ** 2 - x * x))
        b = float(np.degrees(np.arccos(z / radius)))
        c = (0.0 if x > 0 else 180.0) if b > 1e-9 else c_prev
        c = c if c_prev is None else c_prev + ((c - c_prev + 180.0) % 360.0 - 180.0)
        c_prev = c
        head = f"G0 X{x:.4f} Y0 Z{z - radius + 10:.4f} B{b:.4f} C{c:.4f}\nG1 F{feed_mm_min:g} " if k == 0 else ""
        lines.append(f"{head}X{x:.4f} Y0 Z{z - radius + 10:.4f} B{b:.4f} C{c:.4f}")
    return lines + ["M30"]

