"""The readers on the real recordings in ../shared (skipped when absent)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.imu import load_recording

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "imu"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/imu not present")


def _need(p: Path) -> Path:
    if not p.exists():
        pytest.skip(f"{p} not present")
    return p


def test_aymdi_phyphox():
    rec = load_recording(_need(DATA / "aymdi-loop"), gt_steps=168, gt_distance=116.0, gt_closed_loop=True)
    assert rec.meta["reader"] == "phyphox" and rec.mag is not None and rec.gyr is not None
    assert 104 < rec.duration < 106
    assert rec.meta["native_rates_hz"]["acc"] == pytest.approx(100.7, abs=0.1)


def test_oxford_traces_gt_steps():
    d = _need(DATA / "oxford-stepcounter")
    hand = load_recording(next(d.glob("user1_hand_*.csv")))
    pocket = load_recording(next(d.glob("user1_frontpocket_*.csv")))
    assert hand.gt_steps == 326 and pocket.gt_steps == 327
    assert hand.gyr is None and 190 < hand.duration < 196


def test_ipin_logfile():
    rec = load_recording(_need(DATA / "ipin2023" / "IPIN2023_T3_TrainingTrial01_repetition01.txt"))
    assert rec.meta["reader"] == "ipin"
    assert rec.gt_points.shape == (14, 3)
    assert np.allclose(rec.gt_points[0, 1:], 0.0) and rec.gt_points[0, 0] == pytest.approx(61.4235)
    assert rec.gt_distance == pytest.approx(101.6, abs=0.5)      # README: ~101 m out-and-back
    assert rec.meta["native_rates_hz"]["gyr"] == pytest.approx(100.0, abs=0.5)
    assert rec.meta["native_rates_hz"]["acc"] == pytest.approx(50.0, abs=0.5)
    assert rec.t[0] < 1.0 and 231 < rec.t[-1] < 233              # app clock


def test_xio_needs_unit_options():
    rec = load_recording(_need(DATA / "xio-fusion" / "sensor_data.csv"))  # detected preset: deg/s and g
    assert np.median(np.linalg.norm(rec.acc, axis=1)) == pytest.approx(9.75, abs=0.1)
    assert 40 < np.median(np.linalg.norm(rec.mag, axis=1)) < 46
