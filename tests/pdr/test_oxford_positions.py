"""benchmarks/oxford_positions.py: reads the Oxford DataSet's optimisation/ layout and reports count errors."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.pdr.config import PDRConfig
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk

from tests.conftest import load_benchmark

REPO = Path(__file__).resolve().parents[2]


def _mod(monkeypatch):
    return load_benchmark("oxford_positions.py", monkeypatch)


def _folder(tmp_path: Path, gt_steps: int) -> Path:
    """One 30 s walk written the way the DataSet stores it: 200 Hz, ns timestamps, an accuracy column."""
    walk = synthetic_walk(duration_s=30.0, fs=200.0, step_freq=1.8, amp=2.5, seed=3)
    d = tmp_path / "optimisation" / "data" / "Pixel_X_Hard_BackPocket_1"
    d.mkdir(parents=True)
    ts = (1_000_000_000 + walk.t * 1e9).astype(np.int64)
    with open(d / "accelerometer.csv", "w") as f:
        for t, (x, y, z) in zip(ts, walk.acc):
            f.write(f"{t},3,{x:.6f},{y:.6f},{z:.6f}\n")
    (tmp_path / "optimisation" / "stats.csv").write_text(
        "#dir, user, phone, position, surface, duration(s), steps \n"
        f"Pixel_X_Hard_BackPocket_1, X, Pixel, BackPocket, Hard, 30, {gt_steps}\n"
        "Missing_Trace_1, X, Pixel, InHand, Hard, 30, 50\n")
    return tmp_path / "optimisation"


def test_counts_and_per_position_table(monkeypatch, tmp_path, capsys):
    b = _mod(monkeypatch)
    root = _folder(tmp_path, gt_steps=54)
    rows = b.count_errors(root, PDRConfig(heading_mode="initial"))
    assert [r["trace"] for r in rows] == ["Pixel_X_Hard_BackPocket_1"]      # the trace without data is skipped
    # the same count as run_pdr on the walk resampled to 100 Hz, and about 1.8 steps/s x 30 s
    ref = synthetic_walk(duration_s=30.0, fs=100.0, step_freq=1.8, amp=2.5, seed=3)
    n = rows[0]["ours"]
    assert abs(n - run_pdr(ref, PDRConfig(heading_mode="initial")).n_steps) <= 1 and 50 <= n <= 56
    assert rows[0]["error_pct"] == pytest.approx(100.0 * (n - 54) / 54)
    assert b.main(["--root", str(root)]) == 0
    out = capsys.readouterr().out
    assert "| backpocket | 1 |" in out and "| **all** | 1 |" in out


def test_bad_folder_and_bad_stats_are_one_line(monkeypatch, tmp_path, capsys):
    b = _mod(monkeypatch)
    assert b.main(["--root", str(tmp_path)]) == 2
    assert "no stats.csv" in capsys.readouterr().err
    root = _folder(tmp_path, gt_steps=54)
    (root / "stats.csv").write_text("#dir, user, phone, position, surface, duration(s), steps\nA, X, P, Hand, Hard, 30, many\n")
    assert b.main(["--root", str(root)]) == 2
    err = capsys.readouterr().err.strip()
    assert "stats.csv: line 2: steps 'many' is not a whole number" in err and "\n" not in err
    assert b.main(["--root", str(root), "--pdr", "nope"]) == 2
    assert "pdr preset 'nope'" in capsys.readouterr().err
