"""Re-measuring only around changed moves: the reused samples are those a full sampling gives."""

import numpy as np
import pytest

from conftest import write_program
from fircnc.fir import FirChain
from fircnc.gcode import parse_program
from fircnc.machine import load_machine
from fircnc.planner import PlanOptions, programmed_pulses, waypoints_pq
from fircnc.programs import moves_to_gcode
from fircnc.trajectory import Plan, layout, resample, sample

RATE = 1000.0


def wave_program(moves: int, tilt: float, miss: float) -> str:
    """Moves of 0.5 mm along a wave; the tool tilts from +tilt to -tilt about Y, ``miss`` rad
    beside the vertical (an A/C table's singularity: 0 passes through it)."""
    x = 0.5 * np.arange(moves + 1)
    tip = np.column_stack([x, 2 * np.sin(0.05 * x), np.zeros_like(x)])
    lean = np.linspace(tilt, -tilt, moves + 1)
    axis = np.column_stack([np.sin(lean), np.full_like(x, np.sin(miss)), np.ones_like(x)])
    return "\n".join(moves_to_gcode(tip, axis, 1800, rapid_first=False)) + "\n"


def plans(tmp_path, miss, changed, aligned):
    machine = load_machine("trunnion-ac")
    program = parse_program(write_program(tmp_path, wave_program(60, 0.2, miss)), machine)
    options = PlanOptions.for_machine(machine)
    way = waypoints_pq(program, options.tool_offset)
    fir = FirChain((0.1, 0.06))
    pulse = programmed_pulses(program, machine, way)
    overlap = np.full(len(pulse) - 1, 0.12)
    dwell = np.zeros(len(pulse))

    def plan(p, o):
        return Plan(way, layout(p, o, dwell, fir.total_delay), p, o, fir, options.tool_offset,
                    program.move_lines, program.feed)

    old = plan(pulse, overlap)
    new_pulse = pulse.copy()
    new_pulse[changed] *= 1.37
    new_overlap = overlap.copy()
    if aligned:  # each changed gap grows to whole ticks (the planner's make_plan does this)
        change = (new_pulse[:-1] + fir.total_delay - overlap - np.diff(old.start)) * RATE
        new_overlap -= np.where(np.abs(change) < 1e-6, 0.0, np.ceil(change - 1e-6) - change) / RATE
    return machine, options.cone(np.array([options.orientation_tolerance])), old, plan(new_pulse, new_overlap)


@pytest.mark.parametrize("miss", [0.05, 0.0, 0.004])  # clear of the pole, through it, beside it (bridged)
@pytest.mark.parametrize("changed", [[20, 21], [29, 30, 31], [5]])
def test_reused_samples_equal_a_full_sampling(tmp_path, miss, changed):
    machine, cone, old_plan, new_plan = plans(tmp_path, miss, changed, aligned=True)
    old = sample(old_plan, machine, RATE, singular_cone=cone)
    full = sample(new_plan, machine, RATE, singular_cone=cone)
    result = resample(old_plan, old, new_plan, machine, RATE, cone, 0, None)
    if miss == 0.05:
        assert result is not None  # nothing bridged: it always joins up
    if result is None:
        return
    traj, source = result
    reused = source >= 0
    assert reused.mean() > 0.5  # most of the motion is unchanged
    np.testing.assert_allclose(traj.t, full.t)
    np.testing.assert_allclose(traj.tip, full.tip, atol=1e-9)
    np.testing.assert_allclose(traj.axis, full.axis, atol=1e-9)
    # a bridge along the tool path takes its edge derivatives from the samples beside it, which
    # amplifies their rounding (1e-16 at the same instants) to about 1e-10 rad (3e-9 mm) there
    np.testing.assert_allclose(traj.joints, full.joints, atol=1e-8)
    np.testing.assert_array_equal(traj.bridged, full.bridged)


def test_misaligned_ticks_reuse_nothing_after_the_change(tmp_path):
    """Without whole-tick shifts the later samples fall at other instants: none may be reused."""
    machine, cone, old_plan, new_plan = plans(tmp_path, 0.05, [20], aligned=False)
    old = sample(old_plan, machine, RATE, singular_cone=cone)
    result = resample(old_plan, old, new_plan, machine, RATE, cone, 0, None)
    if result is not None:
        traj, source = result
        after = traj.t >= new_plan.start[20]
        assert np.all(source[after] < 0)
        full = sample(new_plan, machine, RATE, singular_cone=cone)
        np.testing.assert_allclose(traj.joints, full.joints, atol=1e-9)


@pytest.mark.parametrize("miss", [0.05, 0.004])
@pytest.mark.parametrize("changed", [[0], [1, 2]])
def test_the_emitted_history_is_kept_and_continued(tmp_path, miss, changed):
    """A window's samples begin with the joints the last window emitted (``history``, the first
    ticks): a stretch solved again near the start must keep them and continue from them, as a
    full sampling does (it used to solve them again as if they came after the history, so the
    measured motion was not the one emitted: a seam's jump went unmeasured)."""
    machine, cone, old_plan, new_plan = plans(tmp_path, miss, changed, aligned=True)
    emitted = sample(old_plan, machine, RATE, singular_cone=cone).joints[:4] + 1e-6  # not the plan's own
    old = sample(old_plan, machine, RATE, singular_cone=cone, history=emitted)
    full = sample(new_plan, machine, RATE, singular_cone=cone, history=emitted)
    np.testing.assert_array_equal(full.joints[:4], emitted)
    result = resample(old_plan, old, new_plan, machine, RATE, cone, 0, emitted)
    if result is None:
        return
    traj, _ = result
    np.testing.assert_array_equal(traj.joints[:4], emitted)
    np.testing.assert_allclose(traj.joints, full.joints, atol=1e-8)
