"""benchmarks/ilc_baseline.py: the competition's baseline PDR re-implemented as a reference."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import load_benchmark

REPO = Path(__file__).resolve().parents[2]
FIX = REPO / "tests" / "fixtures" / "imu"
ILC = REPO / ".." / "shared" / "data" / "imu" / "ilc2020"


def _mod(monkeypatch):
    return load_benchmark("ilc_baseline.py", monkeypatch)


def test_baseline_pieces_on_synthetic_input(monkeypatch):
    b = _mod(monkeypatch)
    # 1.8 Hz walking bounce on gravity, 50 Hz, 20 s: the detector counts about 36 steps
    t = np.arange(0, 20, 0.02)
    acc = np.column_stack([t * 1000.0, 0 * t, 0 * t, 9.81 + 2.5 * np.sin(2 * np.pi * 1.8 * t)])
    ts, rows = b.baseline_steps(acc)
    assert 33 <= len(ts) <= 37 and np.all(np.diff(ts) > 250)
    L = b.baseline_strides(rows)
    assert np.all((L > 0.3) & (L < 1.2))
    # flat phone turned by theta about "up": azimuth = -theta (clockwise from the plan's y axis)
    th = np.full(len(t), 0.4)
    rot = np.column_stack([t * 1000.0, 0 * t, 0 * t, np.sin(th / 2)])
    np.testing.assert_allclose(b.baseline_headings(rot, ts), -0.4, atol=1e-9)


def test_baseline_reads_the_excerpt(monkeypatch):
    b = _mod(monkeypatch)
    raw = b.read_raw(FIX / "ilc_excerpt.txt.gz")
    assert raw["acc"].shape[1] == 4 and raw["way"].shape == (2, 3) and len(raw["rot"]) > 50


@pytest.mark.skipif(not ILC.is_dir(), reason="../shared/data/imu/ilc2020 not present")
def test_benchmark_runs(monkeypatch, capsys):
    assert _mod(monkeypatch).main(["--folder", str(ILC), "--limit", "2"]) == 0
    out = capsys.readouterr().out
    assert "baseline p75" in out and "**mean over 2 files**" in out


@pytest.mark.skipif(not ILC.is_dir(), reason="../shared/data/imu/ilc2020 not present")
def test_benchmark_takes_a_pdr_preset(monkeypatch, capsys):
    assert _mod(monkeypatch).main(["--folder", str(ILC), "--limit", "1", "--pdr", "kf_smooth"]) == 0
    assert "**mean over 1 files**" in capsys.readouterr().out
    assert _mod(monkeypatch).main(["--folder", str(ILC), "--limit", "1", "--pdr", "kf_blend"]) == 0
    assert "**mean over 1 files**" in capsys.readouterr().out
    assert _mod(monkeypatch).main(["--folder", str(ILC), "--limit", "1", "--pdr", "nope"]) == 2
    assert "--pdr nope" in capsys.readouterr().err
