"""CSV writer: one row per servo tick, every float in shortest round-trip form.

Columns: ``t`` (s), the joints in chain order (mm, rotary in deg), ``tcp_x, tcp_y, tcp_z`` (mm,
workpiece frame), ``tool_i, tool_j, tool_k`` (unit tool axis, workpiece frame).
"""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import BinaryIO

import numpy as np

from fircnc.machine import Machine
from fircnc.trajectory import Trajectory
from fircnc.writers.atomic import atomic_path

POSE_COLUMNS = ("tcp_x", "tcp_y", "tcp_z", "tool_i", "tool_j", "tool_k")


def csv_header(machine: Machine) -> list[str]:
    return ["t", *machine.joint_names, *POSE_COLUMNS]


def csv_columns(trajectory: Trajectory, machine: Machine) -> np.ndarray:
    """(N, 12) table in user units (joints in mm and deg)."""
    joints = trajectory.joints * machine.user_scale
    return np.column_stack([trajectory.t, joints, trajectory.tip, trajectory.axis]) + 0.0  # no -0


def write_csv_stream(trajectory: Trajectory, machine: Machine, stream: BinaryIO) -> None:
    """Write the CSV table to a binary stream (pyarrow when present, else Python's repr)."""
    header = csv_header(machine)
    stream.write((",".join(header) + "\n").encode())
    table = csv_columns(trajectory, machine)
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:  # pragma: no cover - pyarrow comes with rerun-sdk
        for row in table.tolist():
            stream.write((",".join(map(repr, row)) + "\n").encode())
        return
    arrow = pa.table({name: table[:, i] for i, name in enumerate(header)})
    pacsv.write_csv(arrow, stream, write_options=pacsv.WriteOptions(include_header=False))


def write_csv(trajectory: Trajectory, machine: Machine, path: str | Path) -> None:
    """Write the CSV to ``path`` atomically, or to stdout for ``-``."""
    if str(path) == "-":
        buffer = io.BytesIO()
        write_csv_stream(trajectory, machine, buffer)
        sys.stdout.buffer.write(buffer.getvalue())
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        write_csv_stream(trajectory, machine, handle)


def read_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read a fircnc CSV back: header names and the (N, columns) float table."""
    with open(path, encoding="utf-8") as handle:
        header = handle.readline().strip().split(",")
        data = np.loadtxt(handle, delimiter=",", ndmin=2)
    return header, data
