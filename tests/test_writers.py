"""MCAP and Rerun writers read back through their own libraries, against the CSV."""

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import SAMPLES
from fircnc.cli import main
from fircnc.writers.csv import read_csv

PROGRAM = SAMPLES / "zigzag-reversals.nc"
WINDOW = 2


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("writers")
    runner = CliRunner()
    for suffix in ("csv", "mcap", "rrd"):  # several planning windows: the writers take block after block
        result = runner.invoke(main, ["interpolate", str(PROGRAM), "--window", str(WINDOW), "-o", str(folder / f"p.{suffix}")])
        assert result.exit_code == 0, result.output
    header, data = read_csv(folder / "p.csv")
    return folder, header, data


def test_mcap_messages_match_the_csv(outputs):
    from mcap.reader import make_reader

    folder, header, data = outputs
    with open(folder / "p.mcap", "rb") as f:
        reader = make_reader(f)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        joints, poses, scenes = [], [], []
        for schema, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            {"/joint_states": joints, "/tool_pose": poses, "/programmed_path": scenes}[channel.topic].append(
                (message.log_time, body, schema.name))
    assert len(joints) == len(poses) == len(data) and len(scenes) == 1
    assert meta["fircnc"]["machine"] == "trunnion-ac"
    assert poses[0][2] == "foxglove.PoseInFrame" and scenes[0][2] == "foxglove.SceneUpdate"
    np.testing.assert_array_equal([lt for lt, _, _ in joints], np.round(data[:, 0] * 1e9).astype(np.int64))
    si = np.array([1e-3, 1e-3, 1e-3, np.pi / 180, np.pi / 180])
    pos = np.array([body["position"] for _, body, _ in joints])
    np.testing.assert_allclose(pos, data[:, 1:6] * si, rtol=1e-14, atol=1e-18)
    # velocities and accelerations: backward differences across the block seams too
    vel = np.array([body["velocity"] for _, body, _ in joints])
    acc = np.array([body["acceleration"] for _, body, _ in joints])
    np.testing.assert_allclose(vel[1:], np.diff(data[:, 1:6] * si, axis=0) * 1000.0, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(acc[2:], np.diff(data[:, 1:6] * si, 2, axis=0) * 1e6, rtol=1e-5, atol=1e-6)
    assert joints[0][1]["name"] == header[1:6]
    tip = np.array([[b["pose"]["position"][k] for k in "xyz"] for _, b, _ in poses])
    np.testing.assert_allclose(tip, data[:, 6:9] * 1e-3, rtol=1e-14, atol=1e-18)
    # the pose's z axis is the tool axis
    q = np.array([[b["pose"]["orientation"][k] for k in "xyzw"] for _, b, _ in poses])
    x, y, z, w = q.T
    z_axis = np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    np.testing.assert_allclose(z_axis, data[:, 9:12], atol=1e-12)


def _rrd_columns(path):
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        out.setdefault(chunk.entity_path, []).append(batch)
    return out


def test_rerun_recording_matches_the_csv(outputs):
    folder, header, data = outputs
    entities = _rrd_columns(folder / "p.rrd")
    for name in ("/tool", "/errors/tool_tip", "/joints/C/jerk", "/joints/X/velocity_limit_max"):
        assert name in entities, sorted(entities)
    for prefix in ("/path/programmed/", "/path/smoothed/", "/path/tool_axes/"):  # one strip per block
        assert sum(name.startswith(prefix) for name in entities) >= 2, sorted(entities)
    # the smoothed strips join up into the whole tool-tip path
    strips = [np.array(entities[n][0].column("LineStrips3D:strips").to_pylist()[0][0])
              for n in sorted(n for n in entities if n.startswith("/path/smoothed/"))]
    path = np.concatenate([strips[0]] + [s[1:] for s in strips[1:]])
    np.testing.assert_allclose(path, data[:, 6:9], rtol=1e-6, atol=1e-4)
    batches = entities["/joints/X/position"]
    values = np.concatenate([np.concatenate(b.column("Scalars:scalars").to_pylist()) for b in batches])
    times = np.concatenate([b.column("t").cast("int64").to_numpy() for b in batches])
    order = np.argsort(times)
    np.testing.assert_array_equal(values[order], data[:, 1])
    np.testing.assert_array_equal(times[order], np.round(data[:, 0] * 1e9).astype(np.int64))
    velocity = sum(b.num_rows for b in entities["/joints/X/velocity"])
    assert velocity == len(data) - 1


def test_rerun_spawn_without_display_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "p.csv"
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "--rerun", "-o", str(out)])
    assert result.exit_code == 2 and "-o OUT.rrd" in result.output and not out.exists()


def test_import_stays_light():
    code = "import sys, fircnc, fircnc.cli; print('mcap' in sys.modules, 'rerun' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.split() == ["False", "False"]


def test_live_stream_to_a_headless_viewer(tmp_path, outputs):
    import shutil
    import socket
    import time

    if shutil.which("rerun") is None:
        pytest.skip("the rerun command is not installed")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    saved = tmp_path / "live.rrd"
    server = subprocess.Popen(["rerun", "--port", str(port), "--bind", "127.0.0.1", "--save", str(saved)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 20
        while time.time() < deadline:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        result = CliRunner().invoke(main, ["interpolate", str(PROGRAM), "--window", str(WINDOW), "-o",
                                           str(tmp_path / "p.csv"), "--rerun-connect",
                                           f"rerun+http://127.0.0.1:{port}/proxy"])
        assert result.exit_code == 0, result.output
        time.sleep(1.0)
    finally:
        server.send_signal(2)
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
    _, _, data = outputs
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        entities = _rrd_columns(saved)
    rows = sum(b.num_rows for b in entities["/joints/X/position"])
    assert rows == len(data)
    assert sum(name.startswith("/path/smoothed/") for name in entities) >= 2  # sent window by window


def test_blocks_arrive_while_planning_proceeds():
    """The first block is handed on before the later windows are planned (a live viewer sees it):
    each window's block once the next window has planned (so that a stuck seam can still be
    planned again), the last two together at the end."""
    import fircnc

    passes = []
    planned = fircnc.stream(SAMPLES / "dense-spiral.nc", progress=lambda stage, step, of: passes.append(stage),
                            window=40)
    seen = []
    for block in planned:
        seen.append(len(passes))
    assert len(seen) >= 3 and seen[0] < seen[-1] < len(passes) + 1
    assert seen == sorted(seen) and len(set(seen[:-1])) == len(seen) - 1 and seen[-2] == seen[-1]


def test_an_unreachable_rerun_viewer_is_a_one_line_error_before_planning(tmp_path):
    """--rerun-connect to a port nothing listens on: exit 2, one line naming host and port, no
    output written (the SDK retried for 7 s, logged errors and dropped the data, exit 0); a
    listening port passes the check; a URL without a host is named."""
    import socket

    from fircnc.errors import FircncError
    from fircnc.writers.rerun import _check_reachable

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    port = server.getsockname()[1]
    _check_reachable(f"rerun+http://127.0.0.1:{port}/proxy")  # something listens: no error
    server.close()
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-o", str(out),
                                       "--rerun-connect", f"rerun+http://127.0.0.1:{port}/proxy"])
    assert result.exit_code == 2 and f"127.0.0.1:{port}" in result.output and not out.exists()
    assert len(result.output.strip().splitlines()) == 1
    with pytest.raises(FircncError, match="not a viewer URL"):
        _check_reachable("nonsense")


def test_an_output_in_a_missing_folder_is_a_one_line_error(tmp_path):
    """-o into a folder that does not exist: exit 2 and one line naming the file and the folder
    (a traceback from the temporary file before); a directory given as the output is named too."""
    from fircnc.errors import FircncError
    from fircnc.writers.atomic import atomic_path

    out = tmp_path / "missing" / "out.csv"
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-o", str(out)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1 and str(out.parent) in result.output
    folder = tmp_path / "out.csv"
    folder.mkdir()
    with pytest.raises(FircncError, match="is a directory"):
        with atomic_path(folder):
            pass
