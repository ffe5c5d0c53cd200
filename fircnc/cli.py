"""Command line: ``fircnc interpolate`` and friends. The only module that prints or exits."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from fircnc.errors import FircncError
from fircnc.machine import DEFAULT_MACHINE


def _fail(exc: FircncError) -> None:
    click.echo(str(exc), err=True)
    sys.exit(2)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="fircnc")
def main() -> None:
    """fircnc: FIR corner smoothing of 5-axis linear tool-paths into servo-rate joint motion.

    Units: mm, s, degrees for rotary joints; G-code F in mm/min; angle tolerances in rad.
    """


@main.command()
@click.argument("program", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-m", "--machine", default=DEFAULT_MACHINE, show_default=True,
              help="Machine file (YAML) or name of a bundled machine.")
@click.option("-o", "--output", default=None,
              help="Output file; format from the suffix (.csv). '-' writes CSV to stdout. "
                   "[default: PROGRAM with suffix .csv, beside the program]")
@click.option("--tolerance", type=click.FloatRange(min=0), default=None,
              help="Tool-tip corner tolerance in mm (0: exact stop). [default: the machine's]")
@click.option("--angle-tolerance", type=click.FloatRange(min=0), default=None,
              help="Tool-axis corner tolerance in rad (0: exact stop). [default: the machine's]")
@click.option("--tolerance-mode", type=click.Choice(["corner", "contour"]), default="corner", show_default=True,
              help="corner: distance from the corner point to the blend (the paper); "
                   "contour: deviation from the programmed path.")
@click.option("--rate", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Servo rate in Hz. [default: the machine's]")
def interpolate(program: Path, machine: str, output: str | None, tolerance: float | None,
                angle_tolerance: float | None, tolerance_mode: str, rate: float | None) -> None:
    """Smooth PROGRAM (G-code) into a joint trajectory at the servo rate."""
    from fircnc.pipeline import interpolate as run
    from fircnc.writers import write_trajectory

    out = output if output is not None else str(program.with_suffix(".csv"))
    try:
        result = run(program, machine, position_tolerance=tolerance, orientation_tolerance=angle_tolerance,
                     tolerance_mode=tolerance_mode, servo_rate=rate)
        write_trajectory(result.trajectory, result.machine, out)
    except FircncError as exc:
        _fail(exc)
    echo_err = out == "-"
    for line in result.summary_lines():
        click.echo(line, err=echo_err)
    if out != "-":
        click.echo(f"output    {out}", err=echo_err)


if __name__ == "__main__":  # pragma: no cover
    main()
