"""MCAP writer for Foxglove: JSON messages with JSON schemas, chunked and zstd-compressed.

Topics: ``/joint_states`` (per servo sample: names, positions, velocities, accelerations in
SI units, metres and radians, as Foxglove's joint-state panels expect), ``/tool_pose``
(``foxglove.PoseInFrame`` in the workpiece frame, metres), ``/programmed_path`` (one
``foxglove.SceneUpdate`` line list, metres), and a ``fircnc`` metadata record. Log time is the
trajectory time in ns from 0.
"""

from __future__ import annotations

import json
from concurrent.futures import Executor, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from fircnc.machine import Machine
from fircnc.measure import BackwardDifferences
from fircnc.trajectory import Trajectory
from fircnc.writers.atomic import atomic_path
from fircnc.writers.mcap_file import McapFile

JOINT_STATE_SCHEMA = {
    "title": "fircnc.JointState",
    "description": "Joint state at one servo tick. SI units: linear joints in m, m/s, m/s^2; rotary joints in "
                   "rad, rad/s, rad/s^2 (fircnc's CSV uses mm and deg).",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "name": {"type": "array", "items": {"type": "string"}},
        "position": {"type": "array", "items": {"type": "number"}},
        "velocity": {"type": "array", "items": {"type": "number"}},
        "acceleration": {"type": "array", "items": {"type": "number"}},
    },
}
POSE_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    "description": "Tool pose in the workpiece frame, m; the tool axis is the pose's z axis.",
    "type": "object",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {
            "position": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
            "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}}},
    },
}
SCENE_SCHEMA = {"title": "foxglove.SceneUpdate", "description": "Programmed tool-tip path, m", "type": "object"}
FORMAT_THREADS = 2  # number formatting tasks at once (the target machine has 2 cores)


def si_scale(machine: Machine) -> np.ndarray:
    """Per joint, SI units per internal unit: mm -> m for linear joints, rad stays."""
    return np.where(machine.rotary_mask, 1.0, 1e-3)


def quaternions_from_z_to(axis: np.ndarray) -> np.ndarray:
    """(N,4) x y z w quaternions of the shortest rotation taking +z onto each unit ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    w = 1.0 + axis @ z
    xyz = np.cross(np.broadcast_to(z, axis.shape), axis)
    flip = w < 1e-12  # axis = -z: any half turn
    q = np.column_stack([xyz, w])
    q[flip] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _scene(points_mm: np.ndarray) -> dict:
    points = [{"x": p[0] * 1e-3, "y": p[1] * 1e-3, "z": p[2] * 1e-3} for p in points_mm.tolist()]
    return {"deletions": [], "entities": [{
        "timestamp": {"sec": 0, "nsec": 0}, "frame_id": "workpiece", "id": "programmed_path",
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
        "lines": [{"type": 0, "pose": {"position": {"x": 0, "y": 0, "z": 0},
                                        "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}},
                   "thickness": 2, "scale_invariant": True, "points": points,
                   "color": {"r": 0.2, "g": 0.4, "b": 1.0, "a": 1.0}, "colors": [], "indices": []}]}]}


def _json_pieces(parts: list, pool: Executor) -> list:
    """The pieces of one JSON text per row, to be joined row by row (see
    :meth:`~fircnc.writers.mcap_file.McapFile.add_ticks`): literal strings, and (N) number
    columns and (N, k) columns (written as arrays) formatted by pyarrow, vectorised, a column per
    task of ``pool`` (text that reads back to the same double, as json.dumps writes it, though not
    always the same text): the per-message json.dumps was half of the MCAP writer's time."""
    import pyarrow as pa
    import pyarrow.compute as pc

    columns = [part[:, None] if part.ndim == 1 else part for part in parts if not isinstance(part, str)]
    texts = iter(pool.map(lambda column: pc.cast(pa.array(column), pa.string()),
                          [np.ascontiguousarray(c[:, k]) for c in columns for k in range(c.shape[1])]))
    pieces: list = []
    for part in parts:
        if isinstance(part, str):
            pieces.append(part)
        elif part.ndim == 1:
            pieces.append(next(texts))
        else:
            for k in range(part.shape[1]):
                pieces.extend(["[" if k == 0 else ",", next(texts)])
            pieces.append("]")
    return pieces


class McapSink:
    """Writes blocks of samples to an MCAP stream; the programmed path (the blocks' waypoints,
    or ``programmed_tip``) goes in once at the end, at log time 0."""

    def __init__(self, machine: Machine, stream, rate: float, metadata: dict | None = None) -> None:
        from fircnc import __version__

        self.machine, self.rate = machine, rate
        self.names = list(machine.joint_names)
        self.writer = writer = McapFile(stream, library=f"fircnc {__version__}")
        writer.start()
        joint_schema = writer.register_schema("fircnc.JointState", "jsonschema", json.dumps(JOINT_STATE_SCHEMA).encode())
        pose_schema = writer.register_schema("foxglove.PoseInFrame", "jsonschema", json.dumps(POSE_SCHEMA).encode())
        scene_schema = writer.register_schema("foxglove.SceneUpdate", "jsonschema", json.dumps(SCENE_SCHEMA).encode())
        self.joint_ch = writer.register_channel("/joint_states", "json", joint_schema)
        self.pose_ch = writer.register_channel("/tool_pose", "json", pose_schema)
        self.scene_ch = writer.register_channel("/programmed_path", "json", scene_schema)
        meta = {"machine": machine.name, "fircnc_version": __version__, "servo_rate_hz": repr(rate)}
        meta.update({k: str(v) for k, v in (metadata or {}).items()})
        writer.add_metadata("fircnc", meta)
        self.differences = BackwardDifferences(len(machine.joints), rate, orders=2)
        self.si = si_scale(machine)
        self.path: list[np.ndarray] = []

    def write(self, samples) -> None:
        # backward differences in m and rad, zero where no earlier sample exists
        pos = samples.joints * self.si
        vel, acc = (np.nan_to_num(d * self.si) for d in self.differences.add(samples.joints))
        if getattr(samples, "programmed_tip", None) is not None:
            self.path.append(samples.programmed_tip)
        quat = quaternions_from_z_to(samples.axis)
        t_ns = np.round(samples.t * 1e9).astype(np.int64)
        stamp = [t_ns // 1_000_000_000, t_ns % 1_000_000_000]
        names = json.dumps(self.names, separators=(",", ":"))
        tip = samples.tip * 1e-3
        with ThreadPoolExecutor(FORMAT_THREADS) as pool:  # pyarrow formats without the GIL
            joint_msgs = _json_pieces(['{"timestamp":{"sec":', stamp[0], ',"nsec":', stamp[1], '},"name":' + names,
                                     ',"position":', pos, ',"velocity":', vel, ',"acceleration":', acc, "}"], pool)
            pose_msgs = _json_pieces(['{"timestamp":{"sec":', stamp[0], ',"nsec":', stamp[1],
                                    '},"frame_id":"workpiece","pose":{"position":{"x":', tip[:, 0], ',"y":', tip[:, 1],
                                    ',"z":', tip[:, 2], '},"orientation":{"x":', quat[:, 0], ',"y":', quat[:, 1],
                                    ',"z":', quat[:, 2], ',"w":', quat[:, 3], "}}}"], pool)
        self.writer.add_ticks(t_ns, [(self.joint_ch, joint_msgs), (self.pose_ch, pose_msgs)])

    def close(self, programmed_tip: np.ndarray | None = None) -> None:
        path = programmed_tip if programmed_tip is not None else (np.concatenate(self.path) if self.path else None)
        if path is not None:
            self.writer.add_ticks(np.zeros(1, dtype=np.int64), [(self.scene_ch, [json.dumps(_scene(path))])])
        self.writer.finish()


def write_mcap(trajectory: Trajectory, machine: Machine, path: str | Path, metadata: dict | None = None,
               programmed_tip: np.ndarray | None = None) -> None:
    """Write a whole trajectory to an MCAP file atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as stream:
        sink = McapSink(machine, stream, trajectory.rate, metadata)
        sink.write(trajectory)
        sink.close(programmed_tip)


def read_mcap_joints(path: str | Path, machine: Machine) -> tuple[np.ndarray, np.ndarray]:
    """The joint log of an MCAP file with fircnc's ``/joint_states`` topic (whoever wrote it):
    times (N, s, from the log time) and joints (N, n; mm and rad, the machine's internal units).
    Raises ValueError where the topic is missing or its joint names are not the machine's."""
    from mcap.reader import make_reader

    names = list(machine.joint_names)
    si = si_scale(machine)
    times, positions = [], []
    with open(path, "rb") as stream:
        for _, _, message in make_reader(stream).iter_messages(topics=["/joint_states"]):
            body = json.loads(message.data)
            if body.get("name") != names:
                raise ValueError(f"joint names {body.get('name')} are not the machine's {names}")
            times.append(message.log_time)
            positions.append(body["position"])
    if not times:
        raise ValueError("no /joint_states messages")
    order = np.argsort(np.array(times), kind="stable")
    return np.array(times, dtype=np.int64)[order] * 1e-9, np.array(positions, dtype=float)[order] / si
