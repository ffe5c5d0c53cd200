"""Rerun writer: a .rrd file, a live viewer (spawned), or a viewer at a gRPC URL.

Entities: ``path/programmed`` and ``path/smoothed`` (3D line strips, mm), ``path/tool_axes``
(decimated arrows), ``tool`` (the current tool pose on the ``t`` timeline), ``joints/<J>/
position|velocity|acceleration|jerk`` (mm or deg per s^k) with ``.../limit`` reference lines,
``errors/tool_tip`` (mm) and ``errors/tool_axis`` (rad). Time series go through
``send_columns``: one call per series, not one log call per sample.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fircnc.errors import FircncError
from fircnc.machine import Machine
from fircnc.trajectory import Trajectory
from fircnc.writers.atomic import atomic_path

AXES_SHOWN = 200  # tool-axis arrows along the path


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _time_column(t: np.ndarray):
    import rerun as rr

    return rr.TimeColumn("t", duration=np.round(t * 1e9).astype("timedelta64[ns]"))


def log_trajectory(rec, trajectory: Trajectory, machine: Machine, programmed_tip: np.ndarray | None = None,
                   tip_error: np.ndarray | None = None, axis_error: np.ndarray | None = None) -> None:
    """Send a trajectory to a recording stream."""
    import rerun as rr

    from fircnc.measure import joint_derivatives

    t = trajectory.t
    if programmed_tip is not None:
        rec.log("path/programmed", rr.LineStrips3D([programmed_tip], colors=[[80, 120, 255]]), static=True)
    rec.log("path/smoothed", rr.LineStrips3D([trajectory.tip], colors=[[255, 160, 40]]), static=True)
    step = max(1, len(t) // AXES_SHOWN)
    rec.log("path/tool_axes", rr.Arrows3D(vectors=trajectory.axis[::step] * 5.0, origins=trajectory.tip[::step]),
            static=True)
    rec.send_columns("tool", indexes=[_time_column(t)],
                     columns=rr.Transform3D.columns(translation=trajectory.tip))
    scale = machine.user_scale
    derivs = [trajectory.joints] + joint_derivatives(trajectory.joints, trajectory.rate)
    limits = machine.limit_table()
    for j, joint in enumerate(machine.joints):
        for order, name in enumerate(("position", "velocity", "acceleration", "jerk")):
            values = derivs[order][:, j] * scale[j]
            times = t[order:order + len(values)] if order else t
            rec.send_columns(f"joints/{joint.name}/{name}", indexes=[_time_column(times)],
                             columns=rr.Scalars.columns(scalars=values))
            if order:
                limit = limits[j, order - 1] * scale[j]
                for sign, tag in ((1, "max"), (-1, "min")):
                    rec.send_columns(f"joints/{joint.name}/{name}_limit_{tag}",
                                     indexes=[_time_column(t[[0, -1]])],
                                     columns=rr.Scalars.columns(scalars=[sign * limit, sign * limit]))
    for name, values in (("tool_tip", tip_error), ("tool_axis", axis_error)):
        if values is not None:
            rec.send_columns(f"errors/{name}", indexes=[_time_column(t)], columns=rr.Scalars.columns(scalars=values))


def write_rerun(trajectory: Trajectory, machine: Machine, path: str | Path | None = None, spawn: bool = False,
                connect: str | None = None, **extra) -> None:
    """Write an .rrd file (atomically), spawn a viewer, or stream to a viewer at ``connect``."""
    import rerun as rr

    rec = rr.RecordingStream("fircnc")
    if spawn:
        if not has_display():
            raise FircncError("no display to spawn a Rerun viewer on: write a file with -o OUT.rrd instead",
                              "--rerun")
        rec.spawn()
        log_trajectory(rec, trajectory, machine, **extra)
        rec.disconnect()
        return
    if connect:
        rec.connect_grpc(connect)
        log_trajectory(rec, trajectory, machine, **extra)
        rec.flush()
        rec.disconnect()
        return
    with atomic_path(path) as tmp:
        rec.save(str(tmp))
        log_trajectory(rec, trajectory, machine, **extra)
        rec.flush()
        rec.disconnect()
