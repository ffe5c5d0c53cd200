"""Machine files: every bad key named; CLI: defaults, stdout, summary, atomic output."""

import copy

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from conftest import SAMPLES, machine_dict, write_program
from fircnc.cli import main


def bad_machine(mutate):
    data = copy.deepcopy(machine_dict("trunnion-ac"))
    mutate(data)
    return data


MACHINE_CASES = [
    ("missing key", lambda d: d["joints"]["X"].pop("jerk"), "joints.X.jerk: missing key"),
    ("wrong type", lambda d: d["joints"]["Y"].__setitem__("velocity", "fast"), "joints.Y.velocity: must be a number"),
    ("negative limit", lambda d: d["joints"]["A"].__setitem__("acceleration", -5), "joints.A.acceleration: must be positive"),
    ("unknown joint", lambda d: d["joints"].__setitem__("W", {"velocity": 1, "acceleration": 1, "jerk": 1}),
     "joints.W: unknown key"),
    ("unknown top key", lambda d: d.__setitem__("colour", "red"), "colour: unknown key"),
    ("bad joint type", lambda d: d["chains"]["tool"][0].__setitem__("type", "prismatic"), "chains.tool[0].type"),
    ("zero axis", lambda d: d["chains"]["workpiece"][0].__setitem__("axis", [0, 0, 0]), "chains.workpiece[0].axis"),
    ("bad fir", lambda d: d["controller"].__setitem__("fir", [0.1, -0.02]), "controller.fir[1]: must be positive"),
    ("one filter", lambda d: d["controller"].__setitem__("fir", [0.1]), "controller.fir: needs at least two"),
    ("min above max", lambda d: d["joints"]["A"].update({"min": 10, "max": -10}), "joints.A.min: must be below max"),
    ("servo rate too high", lambda d: d["controller"].__setitem__("servo_rate", 2e6),
     "controller.servo_rate: must be at most 100,000 Hz"),
    ("bad rapid fir", lambda d: d["controller"].__setitem__("rapid_fir", "fast"),
     "controller.rapid_fir: must be 'auto' or a list of two or more filter delays in s, got 'fast'"),
    ("negative rapid fir", lambda d: d["controller"].__setitem__("rapid_fir", [0.1, -0.05]),
     "controller.rapid_fir[1]: must be positive"),
    ("rapid fir of another length", lambda d: d["controller"].__setitem__("rapid_fir", [0.1, 0.05, 0.01]),
     "controller.rapid_fir: must have as many delays as controller.fir (2), got 3"),
]


@pytest.mark.parametrize("name,mutate,fragment", MACHINE_CASES, ids=[c[0] for c in MACHINE_CASES])
def test_bad_machine_file(tmp_path, name, mutate, fragment):
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(bad_machine(mutate)))
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-m", str(path),
                                       "-o", str(tmp_path / "o.csv")])
    assert result.exit_code == 2
    assert result.output.strip() == result.output.strip().splitlines()[0]
    assert result.output.startswith(f"{path}: {fragment}"), result.output


def test_a_program_given_as_the_machine_is_named_as_not_a_machine_file(tmp_path):
    """-m part.nc (a slip of the order of arguments): YAML reads the G-code as one string."""
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-m",
                                       str(SAMPLES / "paper-table1.nc"), "-o", str(tmp_path / "o.csv")])
    assert result.exit_code == 2 and not (tmp_path / "o.csv").exists()
    assert result.output.strip() == f"{SAMPLES / 'paper-table1.nc'}: not a machine file: its YAML is a str, not a " \
        "mapping of name, chains, tool_axis, joints and controller", result.output


def test_unknown_machine_name():
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-m", "no-such-mill"])
    assert result.exit_code == 2 and "bundled: head-bc" in result.output


def test_default_output_beside_program_and_summary(tmp_path):
    program = write_program(tmp_path, (SAMPLES / "paper-table1.nc").read_text(), "paper.nc")
    result = CliRunner().invoke(main, ["interpolate", str(program)])
    assert result.exit_code == 0, result.output
    out = tmp_path / "paper.csv"
    assert out.exists()
    assert "2 moves" in result.output and "cycle" in result.output and str(out) in result.output
    rows = out.read_text().splitlines()
    assert rows[0] == "t,X,Y,Z,A,C,tcp_x,tcp_y,tcp_z,tool_i,tool_j,tool_k"
    # round-trip precision: the text parses back to exactly the doubles of the trajectory
    from fircnc.pipeline import interpolate
    from fircnc.writers.csv import csv_columns, read_csv

    interp = interpolate(program)
    _, data = read_csv(out)
    np.testing.assert_array_equal(data, csv_columns(interp.trajectory, interp.machine))


def test_summary_time_line_agrees_with_the_samples_and_the_cycle(tmp_path):
    """The time line: the wall time of the run, and samples a second and seconds of motion a
    second that are the summary's own samples and cycle over it (to the digits printed)."""
    import re

    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-o", str(tmp_path / "o.csv")])
    assert result.exit_code == 0, result.output
    cycle = re.search(r"^cycle +([\d.]+) s .*?, (\d+) samples at", result.output, re.M)
    timing = re.search(r"^time +([\d.]+) s reading, planning and writing \(([\d,]+) samples/s, ([\d,.]+) s of "
                       r"motion a second\)$", result.output, re.M)
    assert cycle and timing, result.output
    wall, rate, realtime = float(timing.group(1)), float(timing.group(2).replace(",", "")), \
        float(timing.group(3).replace(",", ""))
    assert wall > 0
    assert abs(rate * wall - int(cycle.group(2))) <= 0.006 * rate + 1  # wall printed to 0.01 s
    assert abs(realtime * wall - float(cycle.group(1))) <= 0.006 * realtime + 0.05 * wall
    lines = result.output.splitlines()
    assert lines[-1].startswith("output") and lines[-2].startswith("time")


def test_csv_to_stdout_keeps_summary_off_stdout(tmp_path):
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-o", "-"])
    assert result.exit_code == 0
    lines = result.stdout.splitlines()
    assert lines[0].startswith("t,X,Y,Z") and len(lines) > 1000 and lines[-1].count(",") == 11
    assert "cycle" in result.stderr


def test_unknown_suffix_is_an_error(tmp_path):
    out = tmp_path / "o.xyz"
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-o", str(out)])
    assert result.exit_code == 2 and "unknown output format '.xyz'" in result.output and not out.exists()


def test_zero_tolerance_is_exact_stop_through_every_waypoint(tmp_path):
    from fircnc.pipeline import interpolate
    from fircnc.trajectory import evaluate

    interp = interpolate(SAMPLES / "zigzag-reversals.nc", tmp_path and "trunnion-ac", position_tolerance=0.0)
    plan = interp.result.plan
    assert np.all(plan.overlap <= 0)  # no blend; a repaired gap may wait under a tick (ticks line up)
    at_ends = evaluate(plan, plan.end)[:, :3]
    np.testing.assert_allclose(at_ends, interp.program.tip[1:], atol=1e-12)
    assert interp.result.tip_error.max() < 1e-9


def test_help_states_units_and_defaults():
    result = CliRunner().invoke(main, ["interpolate", "--help"])
    assert "mm" in result.output and "rad" in result.output and "Hz" in result.output
    assert "trunnion-ac" in result.output


def test_orientation_only_move_is_timed_on_the_q_path(tmp_path):
    from conftest import unlimited
    from fircnc.pipeline import interpolate

    # 90 deg turn of the tool axis about a fixed tip: Q travels H * sqrt(2) at the programmed feed
    program = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 I0 J0 K1 F600\nI1 J0 K0\n")
    interp = interpolate(program, unlimited("head-bc"), tool_offset=10.0)
    plan = interp.result.plan
    assert plan.tip_length[0] == 0.0
    assert plan.pulse[0] == pytest.approx(10.0 * np.sqrt(2) / 10.0, rel=1e-12)  # Lq / (600 mm/min)
    np.testing.assert_allclose(interp.trajectory.axis[-1], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(interp.trajectory.tip, 0.0, atol=1e-9)


def test_interrupted_write_leaves_nothing(tmp_path, monkeypatch):
    import fircnc.writers.csv as csv_writer

    out = tmp_path / "o.csv"
    out.write_text("old")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(csv_writer, "write_csv_stream", interrupted)
    from fircnc.pipeline import interpolate

    interp = interpolate(SAMPLES / "paper-table1.nc")
    with pytest.raises(KeyboardInterrupt):
        csv_writer.write_csv(interp.trajectory, interp.machine, out)
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["o.csv"]


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGHUP"])
def test_a_terminated_run_leaves_no_temporary_file(tmp_path, signal_name):
    """SIGTERM (a cancelled CI job, `timeout`) ended Python without cleanup and left the hidden
    `.o.csv.*.part` behind; the run now exits 128 + signal with nothing written and an existing
    output untouched."""
    import signal
    import subprocess
    import sys
    import time

    from fircnc.programs import moves_to_gcode, wavy_raster

    program = tmp_path / "raster.nc"
    program.write_text("\n".join(moves_to_gcode(*wavy_raster(6000), 1800)) + "\n")
    out = tmp_path / "o.csv"
    out.write_text("old")
    run = subprocess.Popen([sys.executable, "-m", "fircnc.cli", "interpolate", str(program), "-o", str(out)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".o.csv.*.part")) and run.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert run.poll() is None, "the run ended before its output was opened"
        run.send_signal(getattr(signal, signal_name))
        assert run.wait(timeout=60) == 128 + getattr(signal, signal_name)
    finally:
        run.kill()
    assert "Traceback" not in run.stderr.read().decode()
    assert out.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["o.csv", "raster.nc"]


def test_summary_feed_line_counts_only_moves_with_a_programmed_feed(tmp_path):
    # a rapid (its "feed" is 10x the fastest joint, always cut) must not count as a slowed move
    # nor set the lowest share of programmed feed; that is the slowest G1 move's
    import re

    from fircnc.pipeline import interpolate

    program = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 F600\nG0 X40\nG1 X40 Y2 F600\nX60 Y2 F3000\n", "r.nc")
    result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(tmp_path / "r.csv")])
    assert result.exit_code == 0, result.output
    line = next(l for l in result.output.splitlines() if l.startswith("feed"))
    counted, of, lowest = re.search(r"(\d+) of (\d+) moves at a programmed feed .*lowest ([\d.]+) %", line).groups()
    scale = interpolate(program).result.feed_scale
    assert len(scale) == 3 and int(of) == 2
    fed_scale = scale[1:]  # the rapid is move 0 (the G1 to the start point does not move)
    assert scale[0] > fed_scale.max() and int(counted) == int((fed_scale > 1 + 1e-9).sum())
    assert float(lowest) == pytest.approx(100.0 / fed_scale.max(), abs=0.06)


def test_summary_feed_line_counts_inverse_time_moves_apart(tmp_path):
    # G93 moves have a programmed time, not a feed: counted apart, slowed where their time is
    # too short for the limits (0.01 min for 40 mm is 66.7 mm/s, over the 30 mm/s of X), and
    # in the lowest share (time programmed over time planned)
    import re

    from fircnc.pipeline import interpolate

    program = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 F600\nX10\nG93\nX50 F100\nX51 Y1 F1\n", "g93.nc")
    result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(tmp_path / "g.csv")])
    assert result.exit_code == 0, result.output
    line = next(l for l in result.output.splitlines() if l.startswith("feed"))
    fed, of, timed, of_timed, lowest = re.search(
        r"(\d+) of (\d+) moves at a programmed feed \(G94 F\) and (\d+) of (\d+) in inverse time \(G93\) "
        r".*lowest ([\d.]+) %", line).groups()
    scale = interpolate(program).result.feed_scale
    assert (int(of), int(of_timed)) == (1, 2)
    assert int(timed) == int((scale[1:] > 1 + 1e-9).sum()) >= 1 and int(fed) == int(scale[0] > 1 + 1e-9)
    assert float(lowest) == pytest.approx(100.0 / scale.max(), abs=0.06)


def test_summary_states_the_tolerances_the_program_sets(tmp_path):
    # G64 P0.002 in inches is 0.0508 mm; the bare G64 later goes back to the command line's
    program = write_program(tmp_path, "G20 G90 G94\nG64 P0.002\nG1 X0 Y0 Z0 F60\nX1 Y0.5\nX1.5 Y1\nX2 Y0\nG64\n"
                                      "X2.5 Y0.2\nX3 Y1\n", "t.nc")
    result = CliRunner().invoke(main, ["interpolate", str(program), "--tolerance", "0.2", "-o", str(tmp_path / "t.csv")])
    assert result.exit_code == 0, result.output
    line = next(l for l in result.output.splitlines() if l.startswith("machine"))
    assert "tolerance 0.2 mm / 0.03 rad (in the program's blocks: 0.0508-0.2 mm / 0.03 rad)" in line, line
    plain = write_program(tmp_path, "G21 G90 G94\nG1 X0 Y0 Z0 F600\nX10\nY10\n", "p.nc")
    result = CliRunner().invoke(main, ["interpolate", str(plain), "-o", str(tmp_path / "p.csv")])
    assert result.exit_code == 0 and "in the program" not in result.output


@pytest.mark.parametrize("command", ["interpolate", "report"])
def test_a_trajectory_given_as_the_program_is_named_as_one(tmp_path, command):
    # its CSV header failed as G-code ("'t,': T needs a number"), and interpolate's default
    # output (the program's name as .csv) is the file itself: it must be left as it was
    trajectory = tmp_path / "part.csv"
    trajectory.write_text("t,X,Y,Z,A,C,tcp_x,tcp_y,tcp_z,tool_i,tool_j,tool_k\n0,0,0,0,0,0,0,0,0,0,0,1\n")
    before = trajectory.read_bytes()
    result = CliRunner().invoke(main, [command, str(trajectory)])
    assert result.exit_code == 2
    assert f"{trajectory}: a trajectory (.csv), not a G-code program" in result.output
    assert "fircnc report PROGRAM --log part.csv" in result.output
    assert trajectory.read_bytes() == before


def test_fir_options_one_filter_refused_three_filters_planned(tmp_path):
    """--fir 0.1 (one box: steps in the acceleration, infinite jerk) is a usage error naming the
    option (a traceback from the closed form before); three filters plan within the limits and
    tolerances (the moves' own filters, chosen as two boxes, are not used then: a broadcast error
    before)."""
    from conftest import assert_within_bounds
    from fircnc.gcode import parse_program
    from fircnc.machine import load_machine
    from fircnc.pipeline import interpolate
    from fircnc.planner import PlanOptions

    program = SAMPLES / "zigzag-reversals.nc"
    one = CliRunner().invoke(main, ["interpolate", str(program), "--fir", "0.1", "-o", str(tmp_path / "o.csv")])
    assert one.exit_code == 2 and "--fir" in one.output and "two filters" in one.output
    machine = load_machine("trunnion-ac")
    three = interpolate(program, machine, fir_delays=(0.08, 0.05, 0.03))
    assert three.result.plan.move_delays.shape[1] == 3
    assert_within_bounds(three.trajectory, parse_program(program, machine), machine,
                         PlanOptions.for_machine(machine, fir_delays=(0.08, 0.05, 0.03)))


def test_summary_feed_line_of_a_program_of_rapids_only(tmp_path):
    # no feed move: no share of a programmed feed to state (it said "0 of 0 ... lowest 100.0 %")
    program = write_program(tmp_path, "G21 G90\nG0 X10 Y10 Z10\nG0 X20\nG0 Y0\nM30\n", "rapids.nc")
    result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(tmp_path / "r.csv")])
    assert result.exit_code == 0, result.output
    line = next(l for l in result.output.splitlines() if l.startswith("feed"))
    assert "no moves at a programmed feed" in line and "%" not in line


def test_summary_counts_are_singular_for_one_and_plural_otherwise(tmp_path):
    # "read 1 moves in rotary angles ..." read wrongly; one arc and two dwells here
    text = "G21 G90 G94\nG0 X0 Y0 Z5\nG1 X10 F600\nG4 P0.1\nG2 X20 Y0 I5 J0\nG4 P0.1\nM30\n"
    program = write_program(tmp_path, text, "counts.nc")
    result = CliRunner().invoke(main, ["interpolate", str(program), "-o", str(tmp_path / "c.csv")])
    assert result.exit_code == 0, result.output
    read = [l.split(None, 1)[1] for l in result.output.splitlines() if l.startswith("read")]
    assert "1 arc (G2/G3) as chords" in read and "2 dwells (G4)" in read, read


NOT_FINITE_OPTIONS = [["--tolerance", "nan"], ["--tolerance", "inf"], ["--angle-tolerance", "nan"],
                      ["--rate", "nan"], ["--rate", "inf"], ["--rate", "1e9"], ["--fir", "inf,0.1"],
                      ["--fir", "0.1,nan"]]


@pytest.mark.parametrize("option", NOT_FINITE_OPTIONS, ids=[" ".join(o) for o in NOT_FINITE_OPTIONS])
def test_options_that_are_not_finite_numbers_are_refused_by_name(tmp_path, option):
    """nan passed every bound (nan < 0 is false) and ended in a vague window-seam refusal or a
    traceback; inf rates and delays in messages about moves 'too long to sample'."""
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), *option,
                                       "-o", str(tmp_path / "o.csv")])
    assert result.exit_code == 2, result.output
    assert option[0] in result.output and "Traceback" not in result.output
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("overrides", [dict(position_tolerance=float("nan")), dict(orientation_tolerance=-1.0),
                                       dict(servo_rate=0.0), dict(servo_rate=float("inf")), dict(window=1),
                                       dict(tolerance_mode="point")])
def test_plan_options_refuse_what_no_plan_can_honour(overrides):
    from fircnc.planner import PlanOptions

    with pytest.raises(ValueError, match=next(iter(overrides))):
        PlanOptions(**overrides)


def test_summary_planning_line_gives_the_longest_window_planned(tmp_path):
    """A window grows past --window to put its seam clear of a singularity: a 3-axis program on
    an A/C table (the tool on the pole throughout) plans in windows longer than asked, which the
    summary said were 'of up to 10 moves'. It states the longest window the blocks committed."""
    import fircnc

    zigzag = "".join(f"X{10 * (i % 2)} Y{0.5 * i}\n" for i in range(1, 61))
    program = write_program(tmp_path, "G1 X0 Y0 Z0 I0 J0 K1 F1200\n" + zigzag)
    planned = fircnc.stream(program, "trunnion-ac", window=10)
    longest = max(len(block.pulse) for block in planned)
    line = next(line for line in planned.summary.lines() if line.startswith("planning"))
    assert longest > 10 and f"of at most {longest} moves (--window 10; longer where a seam" in line, line


def test_machines_lists_the_bundled_machines_and_describes_one_in_user_units():
    """`fircnc machines` names every machines/*.yaml; `fircnc machines NAME` gives the file's
    limits in its own units (deg for rotary joints), an endless axis as endless, and the
    singularity: on every bundled machine the vertical tool, where the axis about Z turns freely."""
    from conftest import MACHINE_FILES

    listing = CliRunner().invoke(main, ["machines"])
    names = [p.stem for p in MACHINE_FILES]
    assert listing.exit_code == 0 and [line.split()[0] for line in listing.output.splitlines()[:-1]] == names
    for name in names:
        data = machine_dict(name)
        result = CliRunner().invoke(main, ["machines", name])
        assert result.exit_code == 0, result.output
        rows = {line.split()[0]: line.split() for line in result.output.splitlines()[2:7]}
        for joint, limits in data["joints"].items():
            assert [float(v) for v in rows[joint][2:5]] == pytest.approx(
                [limits["velocity"], limits["acceleration"], limits["jerk"]], rel=1e-5)
            span = "endless" if "min" not in limits else f"{limits['min']:g}..{limits['max']:g}"
            assert rows[joint][5] == span
        about_z = next(j["joint"] for chain in data["chains"].values() for j in chain
                       if j["type"] == "rotary" and j["axis"] == [0, 0, 1])
        assert f"tool axis [0.0, 0.0, 1.0] or its opposite (workpiece frame), where {about_z} turns freely" \
            in result.output
    assert "a fold" in CliRunner().invoke(main, ["machines", "nutating-45"]).output
    assert "a fold" not in CliRunner().invoke(main, ["machines", "head-bc"]).output
    bad = CliRunner().invoke(main, ["machines", "no-such-mill"])
    assert bad.exit_code == 2 and bad.output.startswith("no-such-mill: no machine file")
