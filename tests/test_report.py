"""fircnc report: measurements against brute force, logs that violate, batch JSON and JUnit."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import SAMPLES, brute_force_tip_deviation, fd_ratios
from fircnc.cli import main
from fircnc.gcode_words import written_for
from fircnc.pipeline import interpolate, report_for, report_log
from fircnc.writers.csv import read_csv, write_csv


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    interp = interpolate(SAMPLES / "paper-table1.nc")
    log = tmp_path_factory.mktemp("log") / "paper.csv"
    write_csv(interp.trajectory, interp.machine, log)
    return interp, log


def test_measurements_agree_with_brute_force(paper):
    interp, log = paper
    rep = report_for(interp)
    _, data = read_csv(log)
    assert rep.tip_deviation == pytest.approx(brute_force_tip_deviation(data[:, 6:9], interp.program.tip).max(), abs=1e-9)
    ratios = fd_ratios(data[:, 1:6], 1000.0, interp.machine)
    for j, jr in enumerate(rep.joints):
        for q, quantity in enumerate(("velocity", "acceleration", "jerk")):
            assert jr.peaks[quantity]["ratio"] == pytest.approx(ratios[q, j], rel=1e-6)  # deg in the CSV
    # the log read back measures the same as the plan
    again = report_log(SAMPLES / "paper-table1.nc", log)
    assert again.tip_deviation == pytest.approx(rep.tip_deviation, abs=1e-9)
    assert again.ok and rep.ok
    assert rep.cycle_time == pytest.approx(interp.result.plan.duration, abs=1e-3)


def test_log_with_a_joint_too_fast_fails_naming_it(paper, tmp_path):
    _, log = paper
    header, data = read_csv(log)
    data[:, 0] /= 1.5  # same path 1.5 times faster: X and Z go over their 30 mm/s
    fast = tmp_path / "fast.csv"
    np.savetxt(fast, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    result = CliRunner().invoke(main, ["report", str(SAMPLES / "paper-table1.nc"), "--log", str(fast)])
    assert result.exit_code == 1
    assert "joint X velocity" in result.output and "VIOLATION" in result.output


def test_log_with_a_corner_cut_too_deep_fails_naming_the_line(paper, tmp_path):
    _, log = paper
    header, data = read_csv(log)
    n = len(data)
    a, b = n // 4, 3 * n // 4
    s = np.linspace(0, 1, b - a)[:, None]
    data[a:b, 1:6] = (1 - s) * data[a, 1:6] + s * data[b, 1:6]  # straight across the corner
    cut = tmp_path / "cut.csv"
    np.savetxt(cut, data, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    result = CliRunner().invoke(main, ["report", str(SAMPLES / "paper-table1.nc"), "--log", str(cut), "--json"])
    assert result.exit_code == 1
    doc = json.loads(result.output)
    rep = doc["programs"][0]
    assert not doc["ok"] and rep["tip_deviation"] > 0.3
    assert any(v.startswith("line 5: tool tip") or v.startswith("line 6: tool tip") for v in rep["violations"])


def test_batch_over_samples_json_and_junit(tmp_path):
    junit = tmp_path / "report.xml"
    result = CliRunner().invoke(main, ["report", str(SAMPLES), "--json", "--junit", str(junit), "--jobs", "2"])
    assert result.exit_code == 2  # the *_fails samples are bad input; the batch goes on
    doc = json.loads(result.stdout)
    names = [p["program"] for p in doc["programs"]]
    # the samples written for other machines (their header names them) are left out, and said so
    others = [p for p in SAMPLES.glob("*.nc") if "trunnion-ac" not in (written_for(p) or ["trunnion-ac"])]
    assert others and all(p.name in result.stderr for p in others) and "left out" in result.stderr
    assert names == sorted(names) and len(names) == len(list(SAMPLES.glob("*.nc"))) - len(others)
    for p in doc["programs"]:
        if p["program"].endswith("_fails.nc"):
            assert p["error"].startswith(p["program"] + ":")
        else:
            assert p["ok"] and set(p) >= {"tip_deviation", "axis_deviation", "joints", "cycle_time", "violations"}
    suite = ET.parse(junit).getroot()
    assert suite.tag == "testsuite" and int(suite.get("tests")) == len(names)
    errors = [c for c in suite if c.find("error") is not None]
    assert int(suite.get("errors")) == len(errors) == len(list(SAMPLES.glob("*_fails.nc")))


def test_project_samples_are_within_tolerance():
    """The batch CI of this project: every bundled sample within tolerances and limits."""
    result = CliRunner().invoke(main, ["report", str(SAMPLES), "--exclude", "*_fails.nc", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert " 0 not, 0 bad input" in result.output


@pytest.mark.parametrize("window", [10, 400])
def test_streamed_report_measures_the_blocks_as_one_trajectory(window):
    """`fircnc report` plans and measures window by window; its peaks, deviations and feeds are
    those of the whole output measured at once (differences across the block seams included)."""
    import fircnc
    from fircnc.machine import load_machine
    from fircnc.pipeline import report_stream

    sample = SAMPLES / "wavy-raster.nc"
    machine = load_machine("trunnion-ac")
    blocks = list(fircnc.stream(sample, machine, window=window))
    assert len(blocks) > (1 if window == 10 else 0)
    joints = np.concatenate([b.joints for b in blocks])
    tip = np.concatenate([b.tip for b in blocks])
    rep = report_stream(sample, machine, window=window)
    ratios = fd_ratios(joints * machine.user_scale, 1000.0, machine)
    for j, jr in enumerate(rep.joints):
        for q, quantity in enumerate(("velocity", "acceleration", "jerk")):
            assert jr.peaks[quantity]["ratio"] == pytest.approx(ratios[q, j], rel=1e-7)
        assert jr.range_used[0] == pytest.approx(joints[:, j].min() * machine.user_scale[j])
    program = fircnc.pipeline.parse_program(sample, machine)
    assert rep.tip_deviation == pytest.approx(brute_force_tip_deviation(tip, program.tip).max(), abs=1e-9)
    assert rep.samples == len(joints)
    speed = np.linalg.norm(np.diff(tip, axis=0), axis=1) * 1000.0
    moving = speed[speed > 1e-6]
    assert rep.feed_mean == pytest.approx(moving.mean(), rel=1e-9)
    assert rep.feed_min == pytest.approx(np.percentile(moving, 1), rel=1e-3)  # histogram bins 0.12 % wide
    assert rep.blended_corners == sum(int((b.overlap > 0).sum()) for b in blocks)


def test_report_command_is_the_in_memory_report():
    from fircnc.pipeline import report_for

    result = CliRunner().invoke(main, ["report", str(SAMPLES / "wavy-raster.nc"), "--json", "--jobs", "1"])
    assert result.exit_code == 0, result.output
    streamed = json.loads(result.output)
    streamed = streamed[0] if isinstance(streamed, list) else streamed.get("programs", [streamed])[0]
    memory = report_for(interpolate(SAMPLES / "wavy-raster.nc")).to_dict()
    for key in ("samples", "cycle_time", "tip_deviation", "axis_deviation", "corner_distance", "feed_min",
                "blended_corners", "tip_deviation_line"):
        assert streamed[key] == pytest.approx(memory[key], rel=1e-12), key


def test_log_of_a_retract_then_a_tool_axis_turn_in_place_is_within_tolerance(tmp_path):
    """A retract (G0 Z) and then a turn of the tool axis in place (G0 A30 C90, as CAM posts
    write between 3+2 setups): the samples of the turn are as near the retract's end as the
    turn's own point. Measured against the retract's vertical axis (the first of the tied moves),
    the report of the log found 0.495 rad and failed a program that interpolate measured within
    0.03; like the planner's measure, it takes the tied move whose axis is nearest, the turn's
    axis along its Q path. The independent checker of the tests agrees."""
    from conftest import assert_within_bounds
    from fircnc.gcode import parse_program
    from fircnc.machine import load_machine
    from fircnc.planner import PlanOptions

    program_path = tmp_path / "setups.nc"
    program_path.write_text("G21 G90 G94\nG0 A0 C0\nG0 X10 Y10 Z5\nG1 Z-1 F300\nG1 X20 F1500\nX20 Y20\n"
                            "G0 Z50\nG0 A30 C90\nG0 X0 Y-20 Z20\nG1 Z0 F500\nG1 X10 Y-18 F2000\nX20 Y-20\n")
    log = tmp_path / "setups.csv"
    made = CliRunner().invoke(main, ["interpolate", str(program_path), "-o", str(log)])
    assert made.exit_code == 0, made.output
    result = CliRunner().invoke(main, ["report", str(program_path), "--log", str(log), "--json"])
    assert result.exit_code == 0, result.output
    entry = json.loads(result.output)["programs"][0]
    assert entry["axis_deviation"] <= 0.03
    machine = load_machine("trunnion-ac")
    interp = interpolate(program_path, machine)
    assert entry["axis_deviation"] == pytest.approx(float(interp.result.axis_error.max()), abs=1e-6)
    assert_within_bounds(interp.trajectory, parse_program(program_path, machine), machine,
                         PlanOptions.for_machine(machine))
    # at 0.01 mm / 0.001 rad the turn's axis, on its arc, measured 0.0035 rad off (the Q-chord
    # projection) and a sample at the retract's end 0.0012 rad (the retract's axis, a rounding
    # nearer): "did not meet the tolerances and limits in 60 passes"
    tight = interpolate(program_path, machine, position_tolerance=0.01, orientation_tolerance=0.001)
    assert_within_bounds(tight.trajectory, tight.program, machine, tight.options)


def test_an_mcap_log_reads_as_its_csv_and_unreadable_logs_are_one_line_errors(paper, tmp_path):
    """interpolate writes MCAP too: `report --log x.mcap` measures it as the CSV of the same
    trajectory (its positions are metres and radians, read back to mm and deg); a Rerun
    recording, an MCAP cut short, a binary file named .csv, and CSV logs with a value that is not
    a number, too few samples or columns, or times that do not increase are one-line errors
    naming the line (exit 2)."""
    interp, log = paper
    from fircnc.writers.mcap import write_mcap

    mcap = tmp_path / "paper.mcap"
    write_mcap(interp.trajectory, interp.machine, mcap)
    by_csv = report_log(SAMPLES / "paper-table1.nc", log, interp.machine)
    by_mcap = report_log(SAMPLES / "paper-table1.nc", mcap, interp.machine)
    assert by_mcap.samples == by_csv.samples and by_mcap.cycle_time == pytest.approx(by_csv.cycle_time, abs=1e-12)
    assert by_mcap.tip_deviation == pytest.approx(by_csv.tip_deviation, abs=1e-9)
    assert by_mcap.axis_deviation == pytest.approx(by_csv.axis_deviation, abs=1e-9)
    for a, b in zip(by_mcap.joints, by_csv.joints):
        for quantity in ("velocity", "acceleration", "jerk"):
            assert a.peaks[quantity]["ratio"] == pytest.approx(b.peaks[quantity]["ratio"], rel=1e-6)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[:len(mcap.read_bytes()) // 2])
    binary = tmp_path / "binary.csv"
    binary.write_bytes(mcap.read_bytes())
    rrd = tmp_path / "paper.rrd"
    rrd.write_bytes(b"RRF2")
    lines = log.read_text().splitlines()
    nan_row = lines[7].split(",")
    nan_row[2] = "nan"  # a joint that is not a number: named by its line, not a traceback
    not_a_number = tmp_path / "nan.csv"
    not_a_number.write_text("\n".join(lines[:7] + [",".join(nan_row)] + lines[8:]) + "\n")
    word_row = lines[4].split(",")
    word_row[1] = "abc"
    word = tmp_path / "word.csv"
    word.write_text("\n".join(lines[:4] + [",".join(word_row)] + lines[5:]) + "\n")
    cut_csv = tmp_path / "cut.csv"
    cut_csv.write_text("\n".join(lines[:3]) + "\n" + ",".join(lines[3].split(",")[:6]) + "\n")
    (tmp_path / "nothing.csv").write_text("")
    header, rows = lines[:1], lines[1:]
    logs = {"empty": header, "two": header + rows[:2], "narrow": header + [",".join(r.split(",")[:4]) for r in rows],
            "back": header + rows[:5] + rows[3:4] + rows[5:], "again": header + rows[:5] + rows[4:]}
    for name, text in logs.items():
        (tmp_path / f"{name}.csv").write_text("\n".join(text) + "\n")
    for bad, words in ((cut, "cannot read the log"), (binary, "not a CSV text file"), (rrd, "Rerun recording"),
                       (not_a_number, "nan.csv:8: Y is nan"), (word, "word.csv:5: 'abc' is not a number"),
                       (cut_csv, "cut.csv:4: 6 values where the header has 12 columns"),
                       (tmp_path / "nothing.csv", "nothing.csv:1: the log is empty"),
                       (tmp_path / "empty.csv", "empty.csv: the log has 0 samples"),
                       (tmp_path / "two.csv", "two.csv: the log has 2 samples"),
                       (tmp_path / "narrow.csv", "narrow.csv:2: 4 values where the header has 12 columns"),
                       (tmp_path / "back.csv", "back.csv:7: t = 0.003 s is not after the sample before (t = 0.004 s)"),
                       (tmp_path / "again.csv", "again.csv:7: t = 0.004 s is not after the sample before (t = 0.004 s)")):
        result = CliRunner().invoke(main, ["report", str(SAMPLES / "paper-table1.nc"), "--log", str(bad)])
        assert result.exit_code == 2 and words in result.output and "Traceback" not in result.output, result.output


def test_the_log_search_by_blocks_is_the_whole_search():
    """report --log measures each sample against the whole program; it searches only the blocks
    of moves whose bounding box comes as near as the nearest box's moves: the distances, angles
    and moves are those of path_errors over every move at once (random polylines with turns in
    place, samples beside them, on them, at their waypoints and far away)."""
    from fircnc.gcode import Program
    from fircnc.measure import path_errors
    from fircnc.report import nearest_on_path

    rng = np.random.default_rng(11)
    for trial in range(20):
        n = int(rng.integers(2, 700))
        tip = np.cumsum(rng.normal(0, rng.choice([0.1, 2.0, 20.0]), size=(n + 1, 3)), axis=0)
        turns = rng.random(n + 1) < 0.05
        tip[1:][turns[1:]] = tip[:-1][turns[1:]]  # turns in place
        axis = rng.normal(size=(n + 1, 3)) * [0.2, 0.2, 1.0]
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        program = Program("p.nc", tip, axis, np.arange(n + 1), *(np.zeros(n) for _ in range(7)))
        s = rng.random(500)
        k = rng.integers(0, n, 500)
        samples = tip[k] + s[:, None] * (tip[k + 1] - tip[k]) + rng.normal(0, rng.choice([1e-3, 0.3]), (500, 3))
        samples[:50] = tip[rng.integers(0, n + 1, 50)]  # on waypoints: ties
        samples[50:60] += rng.normal(0, 500.0, (10, 3))  # far off
        sample_axis = rng.normal(size=(500, 3))
        got = nearest_on_path(samples, sample_axis, program, chunk=997)
        want = path_errors(samples, sample_axis, tip, axis, np.ones(500, dtype=int), np.full(500, n))
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
        assert np.all((got[2] == want[2]) | (np.abs(got[1] - want[1]) < 1e-12))


def test_the_grid_holds_every_segment_within_its_reach():
    """path_grid: every segment that comes within REACH cells of a point is among the point's
    candidates (brute-force distances of random points to random polylines of long and short
    segments, on grids finer and coarser than the segments)."""
    from fircnc.measure import segment_projection
    from fircnc.path_grid import REACH, path_grid

    rng = np.random.default_rng(5)
    for trial in range(30):
        n = int(rng.integers(1, 200))
        tip = np.cumsum(rng.normal(0, rng.choice([0.05, 1.0, 30.0]), size=(n + 1, 3)), axis=0)
        cell = float(rng.choice([0.01, 0.3, 5.0]))
        grid = path_grid(tip, cell)
        k, share = rng.integers(0, n, 300), rng.random((300, 1))  # beside the segments, between waypoints
        points = tip[k] + share * (tip[k + 1] - tip[k]) + rng.normal(0, 0.5 * cell, (300, 3))
        owner, seg = grid.candidates(points)
        listed = np.zeros((300, n), dtype=bool)
        listed[owner, seg] = True
        for k in range(n):
            _, dist = segment_projection(points, np.repeat(tip[k:k + 1], 300, 0), np.repeat(tip[k + 1:k + 2], 300, 0))
            within = dist <= REACH * grid.cell
            assert listed[within, k].all(), (trial, k)


def test_the_log_search_on_passes_side_by_side_is_the_whole_search():
    """report --log on passes 0.1 mm apart round one boss (each retract's box spans every pass,
    the search's hard case): the same distances, angles and moves as path_errors over every move,
    for samples on the passes, beside them by up to 2 mm, and far off."""
    from fircnc.gcode import Program
    from fircnc.measure import path_errors
    from fircnc.report import nearest_on_path

    rng = np.random.default_rng(3)
    rows = [[40.0, 0.0, 30.0]]
    for p in range(30):
        r, z = 20 + 0.1 * p, -0.25 * p
        angle = np.linspace(0, 2 * np.pi, 41)
        rows += [[r, 0.0, 10.0]] + [[r * np.cos(a), r * np.sin(a), z] for a in angle] + [[r, 0.0, 10.0]]
    tip = np.array(rows)
    n = len(tip) - 1
    axis = np.tile([0.0, 0.0, 1.0], (n + 1, 1)) + rng.normal(0, 0.1, (n + 1, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    program = Program("boss.nc", tip, axis, np.arange(n + 1), *(np.zeros(n) for _ in range(7)))
    k = rng.integers(0, n, 3000)
    s = rng.random(3000)
    samples = tip[k] + s[:, None] * (tip[k + 1] - tip[k]) + rng.normal(0, 1, (3000, 1)) * \
        rng.choice([1e-4, 0.05, 0.5, 2.0], (3000, 1)) * rng.normal(size=(3000, 3))
    samples[:20] += rng.normal(0, 300.0, (20, 3))  # far off: beyond the coarsest grid
    sample_axis = rng.normal(size=(3000, 3))
    got = nearest_on_path(samples, sample_axis, program, chunk=5000)
    want = path_errors(samples, sample_axis, tip, axis, np.ones(3000, dtype=int), np.full(3000, n))
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got[2], want[2])  # of equals the first, as the whole search


def test_report_outputs_that_cannot_be_written_are_refused_before_planning(tmp_path, monkeypatch):
    """A JUnit file in a missing folder ended a batch in a traceback after planning it all; a
    plot folder that is a file likewise. Both are one-line errors (exit 2) before any program
    is planned, and nothing is left behind."""
    import fircnc.cli as cli

    planned = []
    monkeypatch.setattr(cli, "_report_one", lambda args: planned.append(args))
    missing = tmp_path / "no-such-folder" / "report.xml"
    result = CliRunner().invoke(main, ["report", str(SAMPLES / "paper-table1.nc"), "--junit", str(missing),
                                       "--jobs", "1"])
    assert result.exit_code == 2 and result.output.startswith(f"{missing}: cannot write the output in"), result.output
    a_file = tmp_path / "plots"
    a_file.write_text("not a folder")
    result = CliRunner().invoke(main, ["report", str(SAMPLES / "paper-table1.nc"), "--plot", str(a_file / "x"),
                                       "--jobs", "1"])
    assert result.exit_code == 2 and "cannot make the plot folder" in result.output, result.output
    assert planned == [] and sorted(p.name for p in tmp_path.iterdir()) == ["plots"]


def test_report_table_counts_in_words_and_leaves_out_unknown_corner_errors(paper):
    """One corner is '1 corner blended'; a log measured against its program has no blend
    midpoints, so its table leaves the paper's corner errors out instead of printing nan."""
    from fircnc.report import format_report

    interp, log = paper
    rep = report_for(interp)
    planned, logged = format_report(rep), format_report(report_log(SAMPLES / "paper-table1.nc", log))
    assert "1 corner blended, 0 exact stops" in planned[1]
    # contour mode: the corner point lies farther from the blend than the path does
    assert rep.corner_distance > rep.tip_deviation and f"corner distance {rep.corner_distance:.4f} mm" in planned[2]
    assert "corner angle" in planned[3]
    assert "corner" not in logged[2] + logged[3] and "nan" not in " ".join(logged)


def test_report_and_plot_take_the_planning_options_of_interpolate(tmp_path):
    """report plans 'as interpolate does', but took only the tolerances: a CI check of a program
    meant for `--fir 0.05,0.03 --window 3` planned it on the machine's filters. The options are
    now the same on every planning command and give the same plan."""
    import fircnc

    options = ["--fir", "0.05,0.03", "--window", "3", "--tolerance", "0.1"]
    result = CliRunner().invoke(main, ["report", str(SAMPLES / "zigzag-reversals.nc"), "--json", *options])
    assert result.exit_code == 0, result.output
    reported = json.loads(result.output)["programs"][0]
    planned = fircnc.stream(SAMPLES / "zigzag-reversals.nc", fir_delays=(0.05, 0.03), window=3,
                            position_tolerance=0.1)
    last = max(float(block.t[-1]) for block in planned)
    default = fircnc.stream(SAMPLES / "zigzag-reversals.nc")
    assert reported["cycle_time"] == pytest.approx(last, abs=1e-9)
    assert abs(max(float(block.t[-1]) for block in default) - last) > 0.01  # the options made a difference
    bad = CliRunner().invoke(main, ["report", str(SAMPLES / "zigzag-reversals.nc"), "--fir", "0.1"])
    assert bad.exit_code == 2 and "--fir" in bad.output
    pytest.importorskip("matplotlib")
    figure = tmp_path / "z.png"
    drawn = CliRunner().invoke(main, ["plot", str(SAMPLES / "zigzag-reversals.nc"), "-o", str(figure), *options])
    assert drawn.exit_code == 0 and figure.stat().st_size > 0, drawn.output
