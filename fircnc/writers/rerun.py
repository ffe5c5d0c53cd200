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
from fircnc.measure import BackwardDifferences
from fircnc.trajectory import Trajectory
from fircnc.writers.atomic import atomic_path

AXES_EVERY = 100  # samples between tool-axis arrows along the path


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _time_column(t: np.ndarray):
    import rerun as rr

    return rr.TimeColumn("t", duration=np.round(t * 1e9).astype("timedelta64[ns]"))


class RerunSink:
    """Sends blocks of samples to a recording stream as they come (live viewers see the motion
    while planning proceeds). Time series go through ``send_columns``."""

    def __init__(self, rec, machine: Machine, rate: float) -> None:
        self.rec, self.machine, self.rate = rec, machine, rate
        self.differences = BackwardDifferences(len(machine.joints), rate)
        self.last_tip: np.ndarray | None = None
        self.last_programmed: np.ndarray | None = None
        self.count = self.blocks = 0
        self.t_end = 0.0

    def write(self, samples, programmed_tip: np.ndarray | None = None, tip_error: np.ndarray | None = None,
              axis_error: np.ndarray | None = None) -> None:
        import rerun as rr

        rec, n = self.rec, len(samples.t)
        if n == 0:
            return
        t = samples.t
        programmed_tip = getattr(samples, "programmed_tip", programmed_tip)
        tip_error = getattr(samples, "tip_error", tip_error)
        axis_error = getattr(samples, "axis_error", axis_error)
        tag = f"{self.blocks:06d}"
        if programmed_tip is not None and len(programmed_tip):
            strip = programmed_tip if self.last_programmed is None else np.vstack([self.last_programmed, programmed_tip])
            rec.log(f"path/programmed/{tag}", rr.LineStrips3D([strip], colors=[[80, 120, 255]]), static=True)
            self.last_programmed = programmed_tip[-1:]
        strip = samples.tip if self.last_tip is None else np.vstack([self.last_tip, samples.tip])
        rec.log(f"path/smoothed/{tag}", rr.LineStrips3D([strip], colors=[[255, 160, 40]]), static=True)
        self.last_tip = samples.tip[-1:]
        pick = np.where((self.count + np.arange(n)) % AXES_EVERY == 0)[0]
        if len(pick):
            rec.log(f"path/tool_axes/{tag}", rr.Arrows3D(vectors=samples.axis[pick] * 5.0, origins=samples.tip[pick]),
                    static=True)
        rec.send_columns("tool", indexes=[_time_column(t)], columns=rr.Transform3D.columns(translation=samples.tip))
        scale = self.machine.user_scale
        series = [samples.joints] + self.differences.add(samples.joints)
        for name, values in zip(("position", "velocity", "acceleration", "jerk"), series):
            defined = ~np.isnan(values[:, 0])  # the first samples have no earlier ones to differ from
            if not defined.any():
                continue
            times = t[defined]
            for j, joint in enumerate(self.machine.joints):
                rec.send_columns(f"joints/{joint.name}/{name}", indexes=[_time_column(times)],
                                 columns=rr.Scalars.columns(scalars=values[defined, j] * scale[j]))
        for name, values in (("tool_tip", tip_error), ("tool_axis", axis_error)):
            if values is not None:
                rec.send_columns(f"errors/{name}", indexes=[_time_column(t)], columns=rr.Scalars.columns(scalars=values))
        self.count += n
        self.blocks += 1
        self.t_end = float(t[-1])

    def close(self) -> None:
        import rerun as rr

        limits = self.machine.limit_table()
        scale = self.machine.user_scale
        for j, joint in enumerate(self.machine.joints):
            for order, name in enumerate(("velocity", "acceleration", "jerk")):
                limit = limits[j, order] * scale[j]
                for sign, tag in ((1, "max"), (-1, "min")):
                    self.rec.send_columns(f"joints/{joint.name}/{name}_limit_{tag}",
                                          indexes=[_time_column(np.array([0.0, self.t_end]))],
                                          columns=rr.Scalars.columns(scalars=[sign * limit, sign * limit]))


def recording(path: str | Path | None = None, spawn: bool = False, connect: str | None = None):
    """A recording stream saving to ``path``, spawning a viewer, or connected to ``connect``."""
    import rerun as rr

    rec = rr.RecordingStream("fircnc")
    if spawn:
        if not has_display():
            raise FircncError("no display to spawn a Rerun viewer on: write a file with -o OUT.rrd instead",
                              "--rerun")
        rec.spawn()
    elif connect:
        _check_reachable(connect)
        rec.connect_grpc(connect)
    else:
        rec.save(str(path))
    return rec


RERUN_PORT = 9876  # the viewer's gRPC port where a URL gives none


def _check_reachable(url: str, timeout: float = 2.0) -> None:
    """A one-line error, before any planning, where nothing listens at a viewer URL such as
    ``rerun+http://127.0.0.1:9876/proxy`` (the SDK would retry for seconds and drop the data)."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(url.split("+", 1)[1] if url.startswith("rerun+") else url)
    try:
        host, port = parts.hostname, parts.port or RERUN_PORT
    except ValueError:
        host = port = None
    if not host:
        raise FircncError(f"{url!r} is not a viewer URL (e.g. rerun+http://127.0.0.1:9876/proxy)", "--rerun-connect")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except OSError as exc:
        raise FircncError(f"no Rerun viewer at {host}:{port} ({exc.strerror or exc}): start one with `rerun`, "
                          f"or write a recording with -o OUT.rrd", "--rerun-connect") from None


def finish(rec) -> None:
    rec.flush()
    rec.disconnect()


def write_rerun(trajectory: Trajectory, machine: Machine, path: str | Path | None = None, spawn: bool = False,
                connect: str | None = None, **extra) -> None:
    """Write a whole trajectory to an .rrd file (atomically), a spawned viewer, or one at ``connect``."""
    if spawn or connect:
        rec = recording(spawn=spawn, connect=connect)
        sink = RerunSink(rec, machine, trajectory.rate)
        sink.write(trajectory, **extra)
        sink.close()
        finish(rec)
        return
    with atomic_path(path) as tmp:
        rec = recording(tmp)
        sink = RerunSink(rec, machine, trajectory.rate)
        sink.write(trajectory, **extra)
        sink.close()
        finish(rec)
