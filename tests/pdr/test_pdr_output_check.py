"""``python -m src.pdr output=...`` that cannot be written: one ``error:`` line and exit 2 before the run
(before: the whole PDR ran, then FileExistsError with a traceback and exit 1)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.pdr.test_pdr_cli import _phyphox_walk

REPO = Path(__file__).resolve().parents[2]


def _run(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "src.pdr", *args, f"paths.root_dir={tmp_path}"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def _one_error_line(p: subprocess.CompletedProcess) -> str:
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), p.stderr
    assert "Traceback" not in p.stderr and "steps" not in p.stdout  # refused before the PDR ran
    return lines[0]


def test_output_under_a_file_is_refused_before_the_run(tmp_path):
    d = _phyphox_walk(tmp_path / "walks" / "w")
    (tmp_path / "afile").write_text("x")
    line = _one_error_line(_run(tmp_path, f"recording={d}", f"output={tmp_path / 'afile' / 'out.json'}"))
    assert "afile" in line and "output" in line and "not a folder" in line
    assert not list((tmp_path / "logs" / "pdr" / "runs").glob("*"))  # a failed run leaves no run folder behind


def test_output_that_is_a_folder_is_refused(tmp_path):
    d = _phyphox_walk(tmp_path / "walks" / "w")
    (tmp_path / "res" / "out.json").mkdir(parents=True)
    line = _one_error_line(_run(tmp_path, f"recording={d}", f"output={tmp_path / 'res' / 'out.json'}", "plot=false"))
    assert "out.json" in line and "is a folder" in line


def test_folder_mode_output_under_a_file_is_refused(tmp_path):
    d = _phyphox_walk(tmp_path / "walks" / "w")
    (tmp_path / "afile").write_text("x")
    line = _one_error_line(_run(tmp_path, f"recording={d.parent}", f"output={tmp_path / 'afile' / 'x.json'}",
                                "plot=false"))
    assert "afile" in line and "not a folder" in line


def test_report_without_magnetometer_gives_no_used_fraction():
    """A recording without a magnetometer reports no 'magnetometer used' share (None), not 0 %."""
    import numpy as np

    from src.imu.recording import Recording
    from src.pdr.pipeline import run_pdr
    from src.pdr.report import pdr_report, summary_line

    fs, n = 100.0, 3000
    t = np.arange(n) / fs
    acc = np.zeros((n, 3))
    acc[:, 2] = 9.81 + 2.0 * np.sin(2 * np.pi * 1.8 * t)       # walking-like vertical bounce
    gyr = np.zeros((n, 3))
    rec = Recording(t=t, fs=fs, acc=acc, gyr=gyr, mag=None, name="nomag", source="synthetic")
    rep = pdr_report(rec, run_pdr(rec))
    assert rep["magnetometer_used_fraction"] is None
    assert "magnetometer used" not in summary_line(rep)
