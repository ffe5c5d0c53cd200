"""Writers of a sampled trajectory, chosen by the output file's suffix."""

from __future__ import annotations

from pathlib import Path

from fircnc.errors import FircncError
from fircnc.machine import Machine
from fircnc.trajectory import Trajectory

SUFFIXES = (".csv", ".mcap", ".rrd")


def write_trajectory(trajectory: Trajectory, machine: Machine, path: str | Path, metadata: dict | None = None,
                     programmed_tip=None, tip_error=None, axis_error=None) -> None:
    """Write ``trajectory`` to ``path`` (``-`` is CSV on stdout), format from the suffix.

    mcap and rerun are imported only here, when asked for.
    """
    suffix = ".csv" if str(path) == "-" else Path(path).suffix.lower()
    if suffix == ".csv":
        from fircnc.writers.csv import write_csv

        write_csv(trajectory, machine, path)
        return
    if suffix == ".mcap":
        from fircnc.writers.mcap import write_mcap

        write_mcap(trajectory, machine, path, metadata, programmed_tip)
        return
    if suffix == ".rrd":
        from fircnc.writers.rerun import write_rerun

        write_rerun(trajectory, machine, path, programmed_tip=programmed_tip, tip_error=tip_error,
                    axis_error=axis_error)
        return
    raise FircncError(f"unknown output format {suffix or '(no suffix)'!r}: use one of {', '.join(SUFFIXES)}",
                      str(path))
