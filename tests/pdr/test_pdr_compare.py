"""Disturbance flags vs imufusion's magnetic rejection; overlap scores."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.pdr_compare import compare_disturbance_flags, flag_overlap, imufusion_run
from src.pdr.config import PDRConfig
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk


def test_flag_overlap_scores():
    a = np.array([0, 1, 1, 1, 0, 0], bool)
    b = np.array([0, 0, 1, 1, 1, 0], bool)
    s = flag_overlap(a, b)
    assert s["jaccard"] == pytest.approx(2 / 4)
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == pytest.approx(2 / 3)
    assert s["f1"] == pytest.approx(2 / 3) and s["agreement"] == pytest.approx(4 / 6)
    assert np.isnan(flag_overlap(np.zeros(3, bool), np.zeros(3, bool))["jaccard"])
    with pytest.raises(ValueError, match=r"^mask shapes differ: \(6,\) vs \(3,\)$"):
        flag_overlap(a, b[:3])


def test_detector_and_imufusion_agree_on_a_heading_disturbance():
    # a disturbance that turns the horizontal field by ~50 deg: both must stop trusting the magnetometer
    rec = synthetic_walk(duration_s=40.0, psi0=0.5, disturbance=(15.0, 25.0, (5.0, 25.0, 10.0)),
                         noise={"acc": 0.05, "gyr": 0.002, "mag": 0.2})
    res = run_pdr(rec, PDRConfig(mdr_mode="band", mdr_hold_s=2.0))
    ifu = imufusion_run(rec, magnetic_rejection=10.0, rejection_timeout_s=30.0)
    during = (rec.t > 16.0) & (rec.t < 25.0)
    assert ifu.magnetometer_ignored[during].mean() > 0.9
    assert res.disturbed[during].mean() > 0.9
    c = compare_disturbance_flags(rec, res, ifu)
    assert c["jaccard"] > 0.7 and c["precision"] > 0.8 and c["recall"] > 0.8
    assert len(c["mdr_intervals_s"]) == 1
    lo, hi = c["mdr_intervals_s"][0]
    assert 15.0 < lo < 16.0 and 25.0 < hi < 26.0
