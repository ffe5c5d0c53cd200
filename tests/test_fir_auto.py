"""Filter delays matched to the machine (fir: auto, --fir)."""

import pytest
import yaml
from click.testing import CliRunner

from conftest import SAMPLES, machine_dict, write_program
from fircnc.cli import main
from fircnc.gcode import parse_program
from fircnc.machine import load_machine, machine_from_dict
from fircnc.measure import limit_peaks
from fircnc.pipeline import choose_fir, interpolate
from fircnc.planner import matched_fir_delays


def test_matched_delays_reach_every_limit_of_a_straight_move(tmp_path):
    """T1 = F/A, T2 = A/J: a long X move at F then peaks at V = F, A and J together."""
    machine = load_machine("trunnion-ac")
    x = machine.limits[0]
    path = write_program(tmp_path, f"G21 G90 G94\nG1 X0 Y0 Z0 F{60 * x.velocity:g}\nX200\n")
    program = parse_program(path, machine)
    t1, t2 = matched_fir_delays(program, machine)
    assert (t1, t2) == pytest.approx((x.velocity / x.acceleration, x.acceleration / x.jerk))
    interp = interpolate(path, machine, fir_delays=(t1, t2), own_filters=False)
    peaks = {(p.joint, p.quantity): p.ratio for p in interp.peaks()}
    for quantity in ("velocity", "acceleration", "jerk"):
        assert 0.98 <= peaks[("X", quantity)] <= 1.0 + 1e-6, (quantity, peaks[("X", quantity)])
    # the paper's fixed filters leave acceleration and jerk unused on the same move
    paper = interpolate(path, machine, own_filters=False)
    fixed = {(p.joint, p.quantity): p.ratio for p in paper.peaks()}
    assert fixed[("X", "acceleration")] < 0.7 and fixed[("X", "jerk")] < 0.6
    assert interp.result.plan.duration < paper.result.plan.duration
    # a move from rest to rest takes its own filters by default: the same matched ones
    own = interpolate(path, machine)
    assert own.result.plan.delays[0] == pytest.approx([t1, t2], rel=2e-3)
    assert own.result.plan.duration == pytest.approx(interp.result.plan.duration, rel=1e-3)


def test_delays_respect_the_machines_minimum(tmp_path):
    data = machine_dict("trunnion-ac")
    data["controller"]["fir"] = "auto"
    data["controller"]["fir_min_delay"] = 0.09
    machine = machine_from_dict(data, "auto.yaml")
    assert machine.controller.fir_auto
    program = parse_program(SAMPLES / "paper-table1.nc", machine)
    assert min(matched_fir_delays(program, machine, 0.09)) == pytest.approx(0.09)
    interp = interpolate(SAMPLES / "paper-table1.nc", machine)  # the machine's auto applies
    assert min(interp.options.fir_delays) >= 0.09 - 1e-12


@pytest.mark.parametrize("name", ["paper-table1", "zigzag-reversals", "ac-angles", "blend-modes", "dense-spiral",
                                  "zigzag-3p2-points"])
def test_auto_is_never_slower_than_the_fixed_delays(name):
    """On programs of up to FIR_TRIAL_MOVES moves as planned (collinear runs merged: the 783
    point-spaced moves of zigzag-3p2-points are 31) auto plans the whole program with every
    candidate (the machine's own delays among them), so it is never slower than those (the
    trial on the moves as written chose 67/50 ms for zigzag-3p2-points: 8.53 s against 7.90 s)."""
    machine = load_machine("trunnion-ac")
    fixed = interpolate(SAMPLES / f"{name}.nc", machine)
    auto = interpolate(SAMPLES / f"{name}.nc", machine, fir_delays="auto")
    assert auto.result.plan.duration <= fixed.result.plan.duration + 1e-9
    assert choose_fir(fixed.program, machine, {}) == auto.options.fir_delays
    # and keeps the guarantee on its own delays
    assert auto.result.tip_error.max() <= auto.options.position_tolerance + 1e-9
    assert max(p.ratio for p in limit_peaks(machine, auto.trajectory.joints, 1000.0)) <= 1.0 + 1e-6


def test_auto_refines_the_best_candidate():
    """The dense spiral runs at its programmed feed with the paper's delays (100/60 ms), so
    only a shorter filter delay finishes it sooner; no listed candidate does within the limits,
    but shortening one delay of the best does: auto must find that and beat the fixed delays."""
    machine = load_machine("trunnion-ac")
    fixed = interpolate(SAMPLES / "dense-spiral.nc", machine)
    auto = interpolate(SAMPLES / "dense-spiral.nc", machine, fir_delays="auto")
    assert sum(auto.options.fir_delays) < sum(fixed.options.fir_delays)
    assert auto.result.plan.duration < fixed.result.plan.duration - 1e-3
    assert max(p.ratio for p in limit_peaks(machine, auto.trajectory.joints, 1000.0)) <= 1.0 + 1e-6


def test_fir_option_on_the_command_line(tmp_path):
    out = tmp_path / "p.csv"
    ok = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "--fir", "0.08,0.04", "-o", str(out)])
    assert ok.exit_code == 0 and "FIR 80 + 40 ms" in ok.output
    bad = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "--fir", "0.1,-1", "-o", str(out)])
    assert bad.exit_code == 2 and "--fir" in bad.output


def test_machine_file_rejects_a_bad_fir(tmp_path):
    data = machine_dict("trunnion-ac")
    data["controller"]["fir"] = "fast"
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    result = CliRunner().invoke(main, ["interpolate", str(SAMPLES / "paper-table1.nc"), "-m", str(path)])
    assert result.exit_code == 2 and "controller.fir" in result.output and "auto" in result.output
