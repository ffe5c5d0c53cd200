"""Command line: ``fircnc interpolate`` and friends. The only module that prints or exits."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click

from fircnc.errors import FircncError
from fircnc.fir import ONE_FILTER
from fircnc.machine import DEFAULT_MACHINE, MAX_SERVO_RATE

if TYPE_CHECKING:
    from fircnc.machine import Machine


class FiniteFloatRange(click.FloatRange):
    """A FloatRange that also refuses nan and inf (click's bounds let both through)."""

    name = "float range"

    def convert(self, value, param, ctx):  # type: ignore[no-untyped-def]
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return number


def _fail(exc: FircncError) -> None:
    click.echo(str(exc), err=True)
    sys.exit(2)


def _check_is_program(path: Path) -> None:
    """A trajectory given where a G-code program belongs is named as one (its CSV would fail as
    G-code on its header, and interpolate's default output is the program's name as .csv)."""
    from fircnc.writers import SUFFIXES

    if Path(path).suffix.lower() in SUFFIXES:
        raise FircncError(f"a trajectory ({Path(path).suffix}), not a G-code program: to check one against its "
                          f"program, fircnc report PROGRAM --log {Path(path).name}", str(path))


def _terminal_progress():
    """A one-line progress display on stderr, only when stderr is a terminal."""
    if not sys.stderr.isatty():
        return None, lambda: None

    def show(stage: str, step: int, of: int) -> None:
        click.echo(f"\r{stage}: pass {step} (at most {of})   ", err=True, nl=False)

    return show, lambda: click.echo("\r" + " " * 79 + "\r", err=True, nl=False)


def parse_fir(text: str | None) -> tuple[float, ...] | str | None:
    """``--fir``: None, ``auto``, or comma-separated positive delays in s."""
    if text is None or text.strip().lower() == "auto":
        return None if text is None else "auto"
    try:
        delays = tuple(float(part) for part in text.split(","))
    except ValueError:
        delays = ()
    if not delays or any(not (d > 0 and math.isfinite(d)) for d in delays):
        raise click.BadParameter(f"{text!r}: give 'auto' or positive delays in s, e.g. 0.1,0.06", param_hint="--fir")
    if len(delays) < 2:
        raise click.BadParameter(f"{text!r}: {ONE_FILTER}, e.g. 0.1,0.06", param_hint="--fir")
    return delays


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="fircnc")
def main() -> None:
    """fircnc: FIR corner smoothing of 5-axis linear tool-paths into servo-rate joint motion.

    Units: mm, s, degrees for rotary joints; G-code F in mm/min; angle tolerances in rad.
    """
    _exit_cleanly_on_terminate()


def _exit_cleanly_on_terminate() -> None:
    """SIGTERM (a CI job cancelled, ``timeout``, ``kill``) and SIGHUP end Python without running
    ``finally`` blocks, which left the hidden temporary output file behind: turn them into
    SystemExit (exit 128 + signal, as the shell reports it) so the atomic writer removes it."""
    import signal

    def terminate(signum: int, _frame) -> None:  # type: ignore[no-untyped-def]
        raise SystemExit(128 + signum)

    for name in ("SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), terminate)


def planning_options(command):  # type: ignore[no-untyped-def]
    """The planner's options, the same on every command that plans (interpolate, report, plot);
    :func:`plan_overrides` turns them into :class:`~fircnc.planner.PlanOptions` fields."""
    for option in reversed(_PLANNING_OPTIONS):
        command = option(command)
    return command


def plan_overrides(tolerance: float | None, angle_tolerance: float | None, tolerance_mode: str, rate: float | None,
                   fir: str | None, window: int | None, own_filters: bool, pole_turns: bool,
                   merge_collinear: bool) -> dict:
    """The :func:`planning_options` as PlanOptions fields (None: the machine's or the default)."""
    return dict(position_tolerance=tolerance, orientation_tolerance=angle_tolerance, tolerance_mode=tolerance_mode,
                servo_rate=rate, window=window, fir_delays=parse_fir(fir), own_filters=own_filters,
                pole_turns=pole_turns, merge_collinear=merge_collinear)


_PLANNING_OPTIONS = [
    click.option("--tolerance", type=FiniteFloatRange(min=0), default=None,
                 help="Tool-tip corner tolerance in mm (0: exact stop). [default: the machine's]"),
    click.option("--angle-tolerance", type=FiniteFloatRange(min=0), default=None,
                 help="Tool-axis corner tolerance in rad (0: exact stop). [default: the machine's]"),
    click.option("--tolerance-mode", type=click.Choice(["corner", "contour"]), default="contour", show_default=True,
                 help="contour: deviation from the programmed path (what a machinist measures, LinuxCNC G64 P); "
                      "corner: distance from the corner point to the blend (the paper, Eq. 9)."),
    click.option("--rate", type=FiniteFloatRange(min=0, min_open=True, max=MAX_SERVO_RATE), default=None,
                 help="Servo rate in Hz. [default: the machine's]"),
    click.option("--fir", "fir", default=None, metavar="auto|T1,T2,...",
                 help="FIR filter delays in s (e.g. 0.1,0.06), or 'auto': matched to the program's feed and the "
                      "joint limits (T1 = F/A, T2 = A/J). [default: the machine's]"),
    click.option("--window", type=click.IntRange(min=2), default=None,
                 help="Moves planned at once (fewer where their motion would last over 500,000 servo ticks); memory "
                      "is bounded by the window, not the program. [default: 400]"),
    click.option("--own-filters/--fixed-filters", default=True, show_default=True,
                 help="Moves with exact stops on both sides (G61, rapids between stops, zero tolerance) take the "
                      "shortest filters their joint limits allow; --fixed-filters keeps every move on the --fir "
                      "delays (the paper's scheme)."),
    click.option("--pole-turns/--no-pole-turns", default=True, show_default=True,
                 help="Where the tool axis stops on a singularity (the vertical of an A/C table) and leaves it in "
                      "another direction, stop there and turn the free rotary axis at rest when that is far faster "
                      "than slowing both moves; --no-pole-turns always slows the moves instead."),
    click.option("--merge-collinear/--keep-collinear", default=True, show_default=True,
                 help="Run consecutive moves on one straight line with one tool axis (CAM point spacing, each "
                      "waypoint within 1 % of the tolerance and 0.001 mm of the line) as one move; "
                      "--keep-collinear plans every waypoint as a corner."),
]


@main.command()
@click.argument("program", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-m", "--machine", default=DEFAULT_MACHINE, show_default=True,
              help="Machine file (YAML) or name of a bundled machine.")
@click.option("-o", "--output", default=None,
              help="Output file; format from the suffix (.csv, .mcap, .rrd). '-' writes CSV to stdout. "
                   "[default: PROGRAM with suffix .csv, beside the program]")
@planning_options
@click.option("--rerun", "rerun_spawn", is_flag=True, help="Also stream to a Rerun viewer spawned here (needs a display).")
@click.option("--rerun-connect", metavar="URL", default=None,
              help="Also stream to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy.")
def interpolate(program: Path, machine: str, output: str | None, rerun_spawn: bool, rerun_connect: str | None,
                **planning) -> None:
    """Smooth PROGRAM (G-code) into a joint trajectory at the servo rate.

    The program is read, planned and written window by window: the output grows while the
    planner works, and a live Rerun viewer shows the motion as it is planned.
    """
    import contextlib

    from fircnc.pipeline import stream
    from fircnc.writers import open_sink, output_suffix

    out = output if output is not None else str(program.with_suffix(".csv"))
    show, clear = _terminal_progress()
    try:
        try:
            _check_is_program(program)
            output_suffix(out)
            started = time.perf_counter()
            planned = stream(program, machine, progress=show, **plan_overrides(**planning))
            opts = planned.options
            meta = {"program": str(program), "position_tolerance_mm": opts.position_tolerance,
                    "orientation_tolerance_rad": opts.orientation_tolerance, "tolerance_mode": opts.tolerance_mode}
            with contextlib.ExitStack() as stack:
                sinks = []
                if rerun_spawn or rerun_connect:
                    from fircnc.writers.rerun import RerunSink, finish, recording

                    rec = recording(spawn=rerun_spawn, connect=rerun_connect)
                    stack.callback(finish, rec)
                    sinks.append(RerunSink(rec, planned.machine, opts.servo_rate))
                sinks.append(stack.enter_context(open_sink(out, planned.machine, opts.servo_rate, meta)))
                for block in planned:
                    for sink in sinks:
                        sink.write(block)
                if rerun_spawn or rerun_connect:
                    sinks[0].close()
        finally:
            clear()
    except FircncError as exc:
        _fail(exc)
    wall = max(time.perf_counter() - started, 1e-9)
    echo_err = out == "-"
    summary = planned.summary
    for line in summary.lines():
        click.echo(line, err=echo_err)
    click.echo(f"time      {wall:.2f} s reading, planning and writing ({summary.samples / wall:,.0f} samples/s, "
               f"{summary.duration / wall:,.1f} s of motion a second)", err=echo_err)
    if out != "-":
        click.echo(f"output    {out}", err=echo_err)


@main.command()
@click.argument("program", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-m", "--machine", default=DEFAULT_MACHINE, show_default=True,
              help="Machine file (YAML) or name of a bundled machine.")
@click.option("-o", "--output", default=None, help="PNG file. [default: PROGRAM with suffix .png]")
@planning_options
def plot(program: Path, machine: str, output: str | None, **planning) -> None:
    """Plan PROGRAM and draw path, feeds, joint motion against limits and errors (PNG; needs matplotlib)."""
    from fircnc.pipeline import interpolate as run
    from fircnc.plots import plot_interpolation

    out = output or str(program.with_suffix(".png"))
    try:
        plot_interpolation(run(program, machine, **plan_overrides(**planning)), out)
    except FircncError as exc:
        _fail(exc)
    click.echo(f"output    {out}")


PROGRAM_SUFFIXES = (".nc", ".ngc", ".gcode", ".tap")


def expand_programs(paths: tuple[str, ...]) -> list[Path]:
    """Files as given; directories and globs expand to their G-code files, sorted."""
    import glob

    out: list[Path] = []
    for p in paths:
        matches = sorted(glob.glob(p)) if any(ch in p for ch in "*?[") else [p]
        for m in matches:
            path = Path(m)
            if path.is_dir():
                out += sorted(f for f in path.iterdir() if f.suffix.lower() in PROGRAM_SUFFIXES)
            else:
                out.append(path)
    return out


def _report_one(args: tuple) -> tuple[str, object, str | None]:
    """Plan (or read the log) and measure one program; errors come back as text."""
    from fircnc.pipeline import interpolate as run, report_for, report_log, report_stream

    path, machine, log, options, figure = args
    try:
        _check_is_program(path)
        if log is not None:
            return str(path), report_log(path, log, machine, options["position_tolerance"],
                                         options["orientation_tolerance"]), None
        if figure is None:  # planned and measured window by window: memory bounded by the window
            return str(path), report_stream(path, machine, **options), None
        from fircnc.plots import plot_interpolation

        interp = run(path, machine, **options)
        plot_interpolation(interp, figure)
        return str(path), report_for(interp), None
    except FircncError as exc:
        return str(path), None, str(exc)


def _written_for_others(paths: list[Path], machine: str) -> list[Path]:
    """The programs whose ``( fircnc: machines ... )`` header names machines other than ``machine``
    (a name or a machine file; none where it does not load: each program then reports that)."""
    from fircnc.gcode_words import written_for
    from fircnc.machine import load_machine

    try:
        name = load_machine(machine).name
    except FircncError:
        return []
    return [p for p in paths if p.is_file() and name not in (written_for(p) or [name])]


@main.command()
@click.argument("programs", nargs=-1, required=True)
@click.option("-m", "--machine", default=DEFAULT_MACHINE, show_default=True,
              help="Machine file (YAML) or name of a bundled machine.")
@click.option("--log", "log", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Measure this joint log against the one PROGRAM instead of planning: fircnc's MCAP (.mcap, "
                   "/joint_states in m/rad) or CSV (any other name; columns t, joints in mm/deg).")
@planning_options
@click.option("--json", "as_json", is_flag=True, help="Print one JSON document instead of tables.")
@click.option("--junit", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write JUnit XML, one test case per program.")
@click.option("--jobs", type=click.IntRange(min=1), default=None,
              help="Programs planned in parallel processes. [default: the number of cores]")
@click.option("--exclude", multiple=True, metavar="GLOB",
              help="Leave out programs whose file name matches (repeatable), e.g. '*_fails.nc'.")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Also draw one PNG per planned program into this folder (needs matplotlib).")
def report(programs: tuple[str, ...], machine: str, log: Path | None, as_json: bool, junit: Path | None,
           jobs: int | None, exclude: tuple[str, ...], plot_dir: Path | None, **planning) -> None:
    """Check programs (files, directories, globs) against tolerances and joint limits.

    Each program is planned window by window (as interpolate does) and every servo sample is
    measured as it comes, in memory bounded by the window (--plot plans in memory). Exit code
    0: all within tolerances and limits; 1: some are not; 2: bad input (bad files are
    reported and the batch goes on).
    """
    import json
    import os

    from fircnc.report import format_report, junit_xml
    from fircnc.wording import count
    from fircnc.writers.atomic import atomic_path, check_writable

    import fnmatch

    paths = [p for p in expand_programs(programs) if not any(fnmatch.fnmatch(p.name, g) for g in exclude)]
    others = _written_for_others(paths, machine)
    if others:  # (the bundled samples name their machines in a header comment)
        click.echo(f"left out {count(len(others), 'program')} written for other machines "
                   f"('( fircnc: machines ... )'): {', '.join(p.name for p in others)}", err=True)
        paths = [p for p in paths if p not in others]
    if not paths:
        click.echo(f"{' '.join(programs)}: no G-code files ({', '.join(PROGRAM_SUFFIXES)})", err=True)
        sys.exit(2)
    if log is not None and len(paths) != 1:
        click.echo(f"{log}: --log goes with exactly one program", err=True)
        sys.exit(2)
    try:  # before planning: a batch must not end in a report it cannot write
        if junit is not None:
            check_writable(junit)
        if plot_dir is not None:
            plot_dir.mkdir(parents=True, exist_ok=True)
    except FircncError as exc:
        _fail(exc)
    except OSError as exc:
        _fail(FircncError(f"cannot make the plot folder: {exc.strerror or exc}", str(plot_dir)))
    options = plan_overrides(**planning)
    work = [(p, machine, log, options, None if plot_dir is None or log is not None else plot_dir / f"{p.stem}.png")
            for p in paths]
    jobs = min(jobs or os.cpu_count() or 1, len(work))
    results: list = []
    show = sys.stderr.isatty()
    with click.progressbar(length=len(work), label="planning", file=sys.stderr if show else open(os.devnull, "w")) as bar:
        if jobs > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(jobs) as pool:
                for item in pool.map(_report_one, work):
                    results.append(item)
                    bar.update(1)
        else:
            for args in work:
                results.append(_report_one(args))
                bar.update(1)
    bad_input = any(r is None for _, r, _ in results)
    failed = any(r is not None and not r.ok for _, r, _ in results)
    if as_json:
        doc = {"programs": [{"program": name, "error": err} if r is None else r.to_dict() for name, r, err in results],
               "ok": not (bad_input or failed)}
        click.echo(json.dumps(doc, indent=2))
    else:
        for name, r, err in results:
            lines = [f"{err}"] if r is None else format_report(r)
            for line in lines:
                click.echo(line, err=r is None)
        ok = sum(1 for _, r, _ in results if r is not None and r.ok)
        click.echo(f"{count(len(results), 'program')}: {ok} within tolerances and limits, "
                   f"{sum(1 for _, r, _ in results if r is not None and not r.ok)} not, "
                   f"{sum(1 for _, r, _ in results if r is None)} bad input")
    if junit is not None:
        try:
            with atomic_path(junit) as tmp:
                tmp.write_text(junit_xml(results), encoding="utf-8")
        except (FircncError, OSError) as exc:
            _fail(exc if isinstance(exc, FircncError)
                  else FircncError(f"cannot write: {exc.strerror or exc}", str(junit)))
    sys.exit(2 if bad_input else 1 if failed else 0)


@main.command()
@click.argument("machine", required=False)
def machines(machine: str | None) -> None:
    """List the bundled machines, or describe MACHINE (a bundled name or a machine file):
    joints with their limits (mm, deg; per s, s^2, s^3), controller settings, singularity."""
    from fircnc.machine import bundled_machine_names, load_machine

    try:
        if machine is None:
            for name in bundled_machine_names():
                m = load_machine(name)
                click.echo(f"{name:<20} {' '.join(j.name for j in m.joints if j.is_rotary)} "
                           f"({_rotary_layout(m)}): {m.description.split('. ')[0].rstrip('.')}")
            click.echo("(fircnc machines NAME for one machine's joints, limits and controller)")
            return
        for line in describe_machine(load_machine(machine)):
            click.echo(line)
    except FircncError as exc:
        _fail(exc)


def _rotary_layout(machine: Machine) -> str:
    """Where the rotary joints sit: on the table (workpiece chain), on the head, or both."""
    chains = {j.chain for j in machine.joints if j.is_rotary}
    return {frozenset({"workpiece"}): "table", frozenset({"tool"}): "head"}.get(frozenset(chains), "head and table")


def describe_machine(machine: Machine) -> list[str]:
    """A machine's joints and limits in user units (mm, deg), its controller, its singularity."""
    from fircnc.kinematics import has_fold, singular_tool_axis

    c = machine.controller
    free, pole = singular_tool_axis(machine)
    out = [f"{machine.name}: {' '.join(machine.description.split())}" if machine.description else machine.name,
           f"  {'joint':<5} {'chain':<9} {'velocity':>10} {'accel':>10} {'jerk':>10}  range",
           ]
    for joint, limit in zip(machine.joints, machine.limits):
        scale, unit = joint.user_scale, joint.unit
        span = "endless" if limit.minimum is None else f"{limit.minimum * scale:g}..{limit.maximum * scale:g} {unit}"
        out.append(f"  {joint.name:<5} {joint.chain:<9} {limit.velocity * scale:>10.6g} "
                   f"{limit.acceleration * scale:>10.6g} {limit.jerk * scale:>10.6g}  {span}")
    out += ["  (velocity in mm/s or deg/s, acceleration per s^2, jerk per s^3)",
            f"  controller: {c.servo_rate:g} Hz, FIR " +
            ("auto" if c.fir_auto else " + ".join(f"{d * 1e3:g}" for d in c.fir_delays) + " ms") +
            ("" if c.rapid_fir is None else ", rapids (G0 that blend) " + " + ".join(f"{d * 1e3:.3g}" for d in c.rapid_fir)
             + " ms") +
            f", tolerance {c.position_tolerance:g} mm / {c.orientation_tolerance:g} rad, H {c.tool_offset:g} mm",
            f"  singularity: tool axis {list(pole)} or its opposite (workpiece frame), where {free} turns freely"
            + ("; a fold where the two solutions meet clear of it (see README, Kinematics)"
               if has_fold(machine) else "")]
    return out


if __name__ == "__main__":  # pragma: no cover
    main()
