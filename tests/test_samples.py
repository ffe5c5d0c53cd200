"""Every bundled machine x every bundled sample, checked by an independent brute-force checker."""

import re

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import GOOD_SAMPLES, MACHINE_FILES, SAMPLES, brute_force_axis_deviation, brute_force_tip_deviation, fd_ratios
from fircnc.cli import main
from fircnc.gcode import parse_program
from fircnc.gcode_words import written_for
from fircnc.kinematics import forward_kinematics
from fircnc.machine import load_machine
from fircnc.writers.csv import read_csv


def sample_machines(path):
    """Machines a sample is written for (``( fircnc: machines a b )``), or None for all."""
    return written_for(path)


@pytest.mark.parametrize("machine_path", MACHINE_FILES, ids=lambda p: p.stem)
@pytest.mark.parametrize("sample", GOOD_SAMPLES, ids=lambda p: p.stem)
def test_machine_x_sample(machine_path, sample, tmp_path):
    check_sample(machine_path, sample, tmp_path, [])


SMALL = [p for p in GOOD_SAMPLES if len(p.read_text().splitlines()) < 60]


@pytest.mark.parametrize("machine_path", [p for p in MACHINE_FILES if p.stem in ("trunnion-ac", "head-bc")],
                         ids=lambda p: p.stem)
@pytest.mark.parametrize("sample", SMALL, ids=lambda p: p.stem)
def test_machine_x_sample_in_small_windows(machine_path, sample, tmp_path):
    """Planned two or three moves at a time, the output keeps every guarantee."""
    check_sample(machine_path, sample, tmp_path, ["--window", "2"])


def check_sample(machine_path, sample, tmp_path, extra):
    machine = load_machine(machine_path)
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(main, ["interpolate", str(sample), "-m", str(machine_path), "-o", str(out), *extra])
    wanted = sample_machines(sample)
    if wanted is not None and machine.name not in wanted:
        assert result.exit_code == 2, result.output
        assert "has no rotary axis" in result.output
        assert not out.exists()
        return
    assert result.exit_code == 0, result.output
    header, data = read_csv(out)
    assert header[1:6] == list(machine.joint_names)
    program = parse_program(sample, machine)
    rate = machine.controller.servo_rate
    # joint limits by finite differences of the written joints
    assert fd_ratios(data[:, 1:6], rate, machine).max() <= 1.0 + 1e-6
    # joint ranges
    q = data[:, 1:6] / machine.user_scale
    low, high = machine.ranges()
    assert np.all(q >= low - 1e-9) and np.all(q <= high + 1e-9)
    # the written pose is the forward kinematics of the written joints
    tip, axis = forward_kinematics(machine, q)
    np.testing.assert_allclose(tip, data[:, 6:9], atol=1e-7)
    np.testing.assert_allclose(axis, data[:, 9:12], atol=1e-9)
    # tolerances, on every sample, against the whole programmed path
    tol_p = np.nanmax(np.append(program.position_tolerance, machine.controller.position_tolerance))
    tol_o = np.nanmax(np.append(program.orientation_tolerance, machine.controller.orientation_tolerance))
    assert brute_force_tip_deviation(data[:, 6:9], program.tip).max() <= tol_p + 1e-9
    assert brute_force_axis_deviation(data[:, 6:9], data[:, 9:12], program.tip, program.axis, 2.0 * tol_p).max() <= tol_o + 1e-6
    # at rest on the first and last programmed point
    np.testing.assert_allclose(data[0, 6:9], program.tip[0], atol=1e-9)
    np.testing.assert_allclose(data[-1, 6:9], program.tip[-1], atol=1e-9)
    assert data[0, 0] == 0.0 and np.allclose(np.diff(data[:, 0]), 1 / rate)


FAILING = sorted(SAMPLES.glob("*_fails.nc"))


@pytest.mark.parametrize("sample", FAILING, ids=lambda p: p.stem)
def test_failing_samples_fail_with_their_message(sample, tmp_path):
    line, fragment = re.search(r"expect: (\d+): ([^)]*?)\s*\)", sample.read_text()).groups()
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(main, ["interpolate", str(sample), "-o", str(out)])
    assert result.exit_code == 2
    message = result.output.strip()
    assert "\n" not in message and "Traceback" not in message
    assert message.startswith(f"{sample}:{line}: ")
    assert fragment in message
    assert not out.exists()


@pytest.mark.parametrize("sample", GOOD_SAMPLES, ids=lambda p: p.stem)
def test_never_slower_than_exact_stop(sample):
    """Blending is kept only where it pays: the cycle is at most the G61 cycle of the same feeds."""
    from fircnc.pipeline import interpolate

    machine = load_machine("trunnion-ac")
    if sample_machines(sample) not in (None, ["trunnion-ac"]) and "trunnion-ac" not in sample_machines(sample):
        pytest.skip("written for other machines")
    result = interpolate(sample, machine, window=10000).result
    stopped = interpolate(sample, machine, window=10000, position_tolerance=0.0).result
    assert result.plan.duration <= result.exact_stop_duration + 1e-9
    # the fallback's exact stop stretches a move measured over a limit in sequence in time (Eq. 14),
    # a --tolerance 0 run cuts its feed in the blending repair: the two agree to a few ppm
    assert result.plan.duration <= stopped.plan.duration * (1 + 1e-5)


def test_a_plan_that_stops_at_every_corner_states_its_own_cycle_as_the_exact_stop(tmp_path):
    """Two moves at F600 whose blend costs more than stopping on the moves' own filters: the
    plan stops at the corner, and the exact-stop (G61) cycle it states is that plan's, the
    --tolerance 0 run's, not the longer one of the fixed filters (2.438 s against 2.241 s: it
    read 'cycle 2.2413 s (exact stop 2.4380 s)' with 0 corners blended)."""
    from fircnc.pipeline import interpolate

    path = tmp_path / "two.nc"
    path.write_text("G21 G90 G94\nG0 X0 Y0 Z0\nG1 X10 Y5 F600\nX20\n")
    result = interpolate(path, "trunnion-ac").result
    stopped = interpolate(path, "trunnion-ac", position_tolerance=0.0).result
    assert np.all(result.plan.overlap <= 0.0)
    assert result.exact_stop_duration == pytest.approx(result.plan.duration, abs=1e-9)
    assert result.exact_stop_duration == pytest.approx(stopped.plan.duration, abs=1e-9)
