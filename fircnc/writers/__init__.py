"""Writers of a sampled trajectory, chosen by the output file's suffix.

Each writer is a sink taking blocks of samples (:class:`~fircnc.engine.Block` or a whole
:class:`~fircnc.trajectory.Trajectory`) one after the other, so a program is written while it
is planned. Files are written atomically: a temporary file is renamed only when complete.
mcap and rerun are imported only inside their writers.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Iterator

from fircnc.errors import FircncError
from fircnc.machine import Machine
from fircnc.trajectory import Trajectory
from fircnc.writers.atomic import atomic_path

SUFFIXES = (".csv", ".mcap", ".rrd")


def output_suffix(path: str | Path) -> str:
    """The format of an output path (``-`` is CSV); an unknown suffix is a FircncError."""
    suffix = ".csv" if str(path) == "-" else Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise FircncError(f"unknown output format {suffix or '(no suffix)'!r}: use one of {', '.join(SUFFIXES)}",
                          str(path))
    return suffix


@contextlib.contextmanager
def open_sink(path: str | Path, machine: Machine, rate: float, metadata: dict | None = None) -> Iterator:
    """A sink with ``write(samples)`` for the output ``path``; the file appears when the block
    of the ``with`` completes without error (``-``: CSV on stdout as it comes)."""
    suffix = output_suffix(path)
    if str(path) == "-":
        from fircnc.writers.csv import CsvSink

        sink = CsvSink(machine, sys.stdout.buffer)
        yield sink
        sink.close()
        sys.stdout.flush()
        return
    with atomic_path(path) as tmp:
        if suffix == ".csv":
            from fircnc.writers.csv import CsvSink

            with open(tmp, "wb") as handle:
                sink = CsvSink(machine, handle)
                yield sink
                sink.close()
        elif suffix == ".mcap":
            from fircnc.writers.mcap import McapSink

            with open(tmp, "wb") as handle:
                sink = McapSink(machine, handle, rate, metadata)
                yield sink
                sink.close()
        else:
            from fircnc.writers.rerun import RerunSink, finish, recording

            rec = recording(tmp)
            sink = RerunSink(rec, machine, rate)
            try:
                yield sink
                sink.close()
            finally:
                finish(rec)


def write_trajectory(trajectory: Trajectory, machine: Machine, path: str | Path, metadata: dict | None = None,
                     programmed_tip=None, tip_error=None, axis_error=None) -> None:
    """Write a whole ``trajectory`` to ``path`` (``-`` is CSV on stdout), format from the suffix."""
    suffix = output_suffix(path)
    if suffix == ".csv":
        from fircnc.writers.csv import write_csv

        write_csv(trajectory, machine, path)
    elif suffix == ".mcap":
        from fircnc.writers.mcap import write_mcap

        write_mcap(trajectory, machine, path, metadata, programmed_tip)
    else:
        from fircnc.writers.rerun import write_rerun

        write_rerun(trajectory, machine, path, programmed_tip=programmed_tip, tip_error=tip_error,
                    axis_error=axis_error)
