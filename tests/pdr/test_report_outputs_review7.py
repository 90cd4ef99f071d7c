"""The single-recording PDR report (``src.pdr.report.write_outputs``) replaces its JSON and trajectory figure
as one set: a run that fails while writing (the file-size limit, as ``ulimit -f``) leaves the previous
report and figure as they were (it removed or replaced them one by one); ``plot=False`` still drops an old
figure when it succeeds."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from src.imu.loader import load_recording
from src.pdr.config import PDRConfig
from src.pdr.pipeline import run_pdr
from src.pdr.report import write_outputs
from src.utils.errors import DataError
from tests.localization.test_review7_outputs import file_size_limit, snapshot

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "imu" / "ipin_excerpt.txt"


@pytest.fixture(scope="module")
def runs():
    rec = load_recording(FIXTURE)
    return rec, run_pdr(rec, PDRConfig()), run_pdr(rec, PDRConfig(declination_deg=30.0))


def test_failed_rewrite_keeps_the_previous_report_and_figure(tmp_path, runs):
    rec, r0, r1 = runs
    js = tmp_path / "pdr.json"
    write_outputs(rec, r0, js, plot=True)
    before = snapshot(tmp_path)
    assert set(before) == {"pdr.json", "pdr_trajectory.png"}
    png_size = (tmp_path / "pdr_trajectory.png").stat().st_size
    with pytest.raises(DataError, match="cannot write"):
        with file_size_limit(png_size // 2):
            write_outputs(rec, r1, js, plot=True)
    assert snapshot(tmp_path) == before            # no new JSON beside the old figure, no temporary left


def test_a_report_that_cannot_be_placed_leaves_the_previous_figure(tmp_path, runs):
    """The figure is written first: when the report then cannot be placed (here a folder stands where the
    JSON goes), the new figure must not have replaced the previous one."""
    rec, r0, r1 = runs
    js = tmp_path / "pdr.json"
    write_outputs(rec, r0, js, plot=True)
    png = tmp_path / "pdr_trajectory.png"
    old_png = png.read_bytes()
    js.unlink()
    js.mkdir()
    with pytest.raises(DataError):
        write_outputs(rec, r1, js, plot=True)
    assert png.read_bytes() == old_png
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pdr.json", "pdr_trajectory.png"]


def test_plot_false_drops_the_old_figure_only_when_it_succeeds(tmp_path, runs):
    rec, r0, r1 = runs
    js = tmp_path / "pdr.json"
    write_outputs(rec, r0, js, plot=True)
    rep = write_outputs(rec, r1, js, plot=False)
    assert not (tmp_path / "pdr_trajectory.png").exists()
    assert "plot" not in json.loads(js.read_text()) and rep["json"] == str(js)
