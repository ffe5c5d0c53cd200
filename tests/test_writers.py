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


def test_the_progress_names_the_program_lines_of_each_window():
    """A long program's passes start again with every window: the progress stage names the
    program lines of the window's new moves, from the first move's line to the last move's,
    each window after the one before (as the planner works through the program)."""
    import re

    import fircnc
    from fircnc.gcode import parse_program
    from fircnc.machine import load_machine

    stages = []
    planned = fircnc.stream(SAMPLES / "dense-spiral.nc", progress=lambda stage, step, of: stages.append(stage),
                            window=40)
    for _ in planned:
        pass
    ranges = []
    for stage in stages:
        match = re.fullmatch(r"lines (\d+)-(\d+), (feed scaling|blending)", stage)
        assert match, stage
        lines = (int(match.group(1)), int(match.group(2)))
        if not ranges or ranges[-1] != lines:
            ranges.append(lines)
    program = parse_program(SAMPLES / "dense-spiral.nc", load_machine("trunnion-ac"))
    assert len(ranges) >= 3
    assert ranges[0][0] == program.move_lines.min() and ranges[-1][1] == program.move_lines.max()
    assert all(a[1] < b[0] for a, b in zip(ranges, ranges[1:]))  # each window's new moves after the last's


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


def _library_mcap(path, ticks, texts):
    """The same messages through the mcap library's own Writer, one add_message each: the reference."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="reference")
        channels = [writer.register_channel(topic, "json", writer.register_schema(topic, "jsonschema", b"{}"))
                    for topic in ("/a", "/b")]
        writer.add_metadata("fircnc", {"k": "v"})
        for i, t in enumerate(ticks.tolist()):
            for channel, column in zip(channels, texts):
                writer.add_message(channel, t, column[i], t)
        writer.finish()


def _chunked_mcap(path, ticks, texts, blocks):
    import pyarrow as pa

    from fircnc.writers.mcap_file import McapFile

    with open(path, "wb") as f:
        out = McapFile(f, library="fircnc test")
        out.start()
        channels = [out.register_channel(topic, "json", out.register_schema(topic, "jsonschema", b"{}"))
                    for topic in ("/a", "/b")]
        out.add_metadata("fircnc", {"k": "v"})
        for part in np.array_split(np.arange(len(ticks)), blocks):
            out.add_ticks(ticks[part], [(c, [pa.array([column[i] for i in part], pa.binary())])
                                        for c, column in zip(channels, texts)])
        out.finish()


def _read(path, **query):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        messages = [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages(**query)]
        meta = [(m.name, m.metadata) for m in reader.iter_metadata()]
    return messages, summary, meta


@pytest.mark.parametrize("chunk_bytes", [1 << 20, 700, 1])
def test_chunked_mcap_reads_as_the_library_writer(tmp_path, monkeypatch, chunk_bytes):
    """Messages built into chunks at once read back, indexed (by time, reversed, one topic) and
    linearly, exactly as the same messages written one by one through the mcap library's Writer;
    CRCs valid, statistics and chunk indexes consistent. Chunks of one tick, of a few, of all."""
    from mcap.reader import NonSeekingReader

    from fircnc.writers import mcap_file

    monkeypatch.setattr(mcap_file, "CHUNK_BYTES", chunk_bytes)
    rng = np.random.default_rng(7)
    ticks = np.cumsum(rng.integers(1, 5_000_000, 300)).astype(np.int64)
    texts = [[json.dumps({"i": i, "x": rng.normal(size=int(rng.integers(0, 6))).tolist()}).encode()
              for i in range(len(ticks))] for _ in range(2)]
    texts[1][5] = b""  # an empty message
    _library_mcap(tmp_path / "ref.mcap", ticks, texts)
    _chunked_mcap(tmp_path / "ours.mcap", ticks, texts, blocks=3)
    ref, ref_summary, ref_meta = _read(tmp_path / "ref.mcap")
    ours, summary, meta = _read(tmp_path / "ours.mcap")
    assert ours == ref and len(ours) == 600 and meta == ref_meta
    for query in (dict(starting_at=int(ticks[40]), ending_before=int(ticks[77])), dict(reverse=True),
                  dict(topics=["/b"])):
        assert _read(tmp_path / "ours.mcap", **query)[0] == _read(tmp_path / "ref.mcap", **query)[0]
    assert len(_read(tmp_path / "ours.mcap", starting_at=int(ticks[40]), ending_before=int(ticks[77]))[0]) == 2 * 37
    stats, ref_stats = summary.statistics, ref_summary.statistics
    assert (stats.message_count, stats.message_start_time, stats.message_end_time) == \
        (ref_stats.message_count, ref_stats.message_start_time, ref_stats.message_end_time)
    assert dict(stats.channel_message_counts) == dict(ref_stats.channel_message_counts) == {1: 300, 2: 300}
    assert stats.chunk_count == len(summary.chunk_indexes) >= (300 if chunk_bytes == 1 else 1)
    with open(tmp_path / "ours.mcap", "rb") as f:  # read linearly, as a stream: the records in order
        linear = [(r.log_time, r.data) for r in NonSeekingReader(f, validate_crcs=True).iter_messages()
                  for r in [r[2]]]
    assert linear == [(m[1], m[3]) for m in ref]
    assert _message_indexes_point_at_their_messages(tmp_path / "ours.mcap") == 600


def _message_indexes_point_at_their_messages(path) -> int:
    """Each message index entry (log time, offset) after a chunk names a message record of its
    channel at that time at that offset of the decompressed chunk; the number of entries."""
    import struct

    import zstandard
    from mcap.records import Chunk, MessageIndex
    from mcap.stream_reader import StreamReader

    entries, chunk = 0, None
    with open(path, "rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Chunk):
                chunk = zstandard.ZstdDecompressor().decompress(record.data, max_output_size=record.uncompressed_size)
            elif isinstance(record, MessageIndex):
                for log_time, offset in record.records:
                    opcode, _, channel, _, at = struct.unpack_from("<BQHIQ", chunk, offset)
                    assert (opcode, channel, at) == (0x05, record.channel_id, log_time)
                    entries += 1
    return entries
