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


def _pdr_cfg(monkeypatch, tmp_path: Path, *overrides: str, mode: str = "RUN"):
    """``src.pdr``'s config as the CLI composes it, HydraConfig set for ``mode`` (restored after the test)."""
    from hydra.core.hydra_config import HydraConfig

    from tests.conftest import compose_cfg

    monkeypatch.setattr(HydraConfig.instance(), "cfg", HydraConfig.instance().cfg)  # undone at teardown
    return compose_cfg("pdr", [*overrides, f"hydra.mode={mode}"], tmp_path)


def test_folder_mode_output_that_is_a_folder_gets_the_tables(monkeypatch, tmp_path, capsys):
    """output=<an existing folder> (or a path ending in /) is the folder of the tables (before: its parent,
    silently); a file path keeps naming the folder it is in."""
    from src.pdr.job import run

    d = _phyphox_walk(tmp_path / "walks" / "w")
    (tmp_path / "res").mkdir()
    tables = ("pdr_folder.json", "pdr_folder.md")
    for output, where in ((tmp_path / "res", tmp_path / "res"), (f"{tmp_path / 'new'}/", tmp_path / "new"),
                          (tmp_path / "f" / "x.json", tmp_path / "f")):
        rep = run(_pdr_cfg(monkeypatch, tmp_path, f"recording={d.parent}", f"output={output}", "plot=false"))
        assert rep["json"] == str(where / "pdr_folder.json")
        assert all((where / n).is_file() for n in tables), list(where.iterdir())
    assert not any((tmp_path / n).exists() for n in tables)   # nothing in the parent of res/ or new/
    assert not (tmp_path / "f" / "x.json").exists()


def test_a_fixed_pdr_output_in_a_multirun_is_refused_before_the_run(monkeypatch, tmp_path, capsys):
    """``-m recording=A,B output=PATH``: every job would overwrite the same report; one line naming output."""
    import pytest

    from src.pdr.job import run
    from src.utils.errors import DataError

    d = _phyphox_walk(tmp_path / "walks" / "w")
    for rec, out in ((d, tmp_path / "o.json"), (d.parent, tmp_path / "res")):
        cfg = _pdr_cfg(monkeypatch, tmp_path, f"recording={rec}", f"output={out}", mode="MULTIRUN")
        with pytest.raises(DataError, match=r"^output=.*: in a multirun \(-m\) every job would write this same output"):
            run(cfg)
    assert not (tmp_path / "o.json").exists() and not (tmp_path / "res").exists()
    assert "steps" not in capsys.readouterr().out                  # refused before the PDR ran
    inside = _pdr_cfg(monkeypatch, tmp_path, f"recording={d}", f"output={tmp_path / 'out' / 'o.json'}", "plot=false",
                      mode="MULTIRUN")                              # in the job's own folder (paths.output_dir)
    assert run(inside)["steps"] == 15


def test_plot_false_removes_the_previous_trajectory_png(tmp_path):
    """A rerun into the same output= with plot=false leaves no old <stem>_trajectory.png beside the new JSON."""
    from src.pdr.pipeline import run_pdr
    from src.pdr.report import write_outputs
    from tests.pdr.synthetic_walk import synthetic_walk

    rec = synthetic_walk(duration_s=8.0)
    res = run_pdr(rec)
    out = tmp_path / "out.json"
    png = tmp_path / "out_trajectory.png"
    assert write_outputs(rec, res, out, plot=True)["plot"] == str(png) and png.is_file()
    (tmp_path / "other_trajectory.png").write_bytes(b"x")         # another report's figure: left alone
    rep = write_outputs(rec, res, out, plot=False)
    assert "plot" not in rep and out.is_file() and not png.exists()
    assert (tmp_path / "other_trajectory.png").is_file()
