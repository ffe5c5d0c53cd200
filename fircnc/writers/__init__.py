"""Writers of a sampled trajectory, chosen by the output file's suffix."""

from __future__ import annotations

from pathlib import Path

from fircnc.errors import FircncError
from fircnc.machine import Machine
from fircnc.trajectory import Trajectory

SUFFIXES = (".csv",)


def write_trajectory(trajectory: Trajectory, machine: Machine, path: str | Path) -> None:
    """Write ``trajectory`` to ``path`` (``-`` is CSV on stdout), format from the suffix."""
    suffix = ".csv" if str(path) == "-" else Path(path).suffix.lower()
    if suffix == ".csv":
        from fircnc.writers.csv import write_csv

        write_csv(trajectory, machine, path)
        return
    raise FircncError(f"unknown output format {suffix or '(no suffix)'!r}: use one of {', '.join(SUFFIXES)}",
                      str(path))
