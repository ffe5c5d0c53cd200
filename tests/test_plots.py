"""Plots: PNGs written (atomically) by `fircnc plot` and `fircnc report --plot`; a clear error without matplotlib."""

import sys

import pytest
from click.testing import CliRunner

from conftest import SAMPLES
from fircnc.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


def test_plot_writes_a_png(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "fig.png"
    result = CliRunner().invoke(main, ["plot", str(SAMPLES / "paper-table1.nc"), "-o", str(out)])
    assert result.exit_code == 0, result.output
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 20000


def test_report_plot_folder(tmp_path):
    pytest.importorskip("matplotlib")
    folder = tmp_path / "figs"
    result = CliRunner().invoke(main, ["report", str(SAMPLES / "paper-table1.nc"), str(SAMPLES / "blend-modes.nc"),
                                       "--plot", str(folder), "--jobs", "1"])
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in folder.iterdir()) == ["blend-modes.png", "paper-table1.png"]


def test_missing_matplotlib_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    out = tmp_path / "fig.png"
    result = CliRunner().invoke(main, ["plot", str(SAMPLES / "paper-table1.nc"), "-o", str(out)])
    assert result.exit_code == 2
    assert "pip install 'fircnc[plot]'" in result.output and not out.exists()
