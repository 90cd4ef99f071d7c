"""Review 7: ground-truth points outside the IMU samples' span are a one-line DataError where a Recording is
validated (every reader, the semi-real and recorded walks and src.pdr build one), beyond a small tolerance;
real logs (their first point up to 0.12 s before the first sample) still load."""
from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from src.imu.loader import load_recording
from src.imu.recording import GT_SPAN_TOLERANCE_S, Recording
from src.utils.errors import DataError

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "imu"


def _rec(gt, source="walk.txt"):
    t = np.arange(1001) / 100.0 + 5.0                     # 5.00 .. 15.00 s
    acc = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    return Recording(t=t, fs=100.0, acc=acc, name="walk", source=source, gt_points=gt)


def test_points_after_the_last_sample_are_an_error():
    gt = [[5.0, 0, 0], [10.0, 5, 0], [20.0, 9, 0], [90.5, 12, 0]]
    with pytest.raises(DataError) as e:
        _rec(gt)
    msg = str(e.value)
    assert "\n" not in msg
    assert msg == ("walk.txt: 2 of 4 ground-truth points lie outside the IMU span 5.000 .. 15.000 s (2 after its end, "
                   f"by up to 75.500 s; tolerance {GT_SPAN_TOLERANCE_S:g} s): no IMU data to score them against")


def test_a_start_point_before_the_first_sample_is_an_error():
    with pytest.raises(DataError, match=r"^walk.txt: 1 of 3 ground-truth points lie outside the IMU span "
                                        r"5.000 .. 15.000 s \(1 before its start, by up to 3.000 s;"):
        _rec([[2.0, 0, 0], [10.0, 5, 0], [14.0, 9, 0]])
    with pytest.raises(DataError, match=r"2 of 3 .*\(1 before its start, 1 after its end, by up to 4.000 s;"):
        _rec([[2.0, 0, 0], [10.0, 5, 0], [19.0, 9, 0]])


def test_points_within_the_tolerance_load():
    # the ILC logs start their first waypoint up to 0.123 s before the first sample; a last point a few
    # tens of ms after the last sample
    rec = _rec([[5.0 - 0.123, 0, 0], [10.0, 5, 0], [15.0 + 0.05, 9, 0]])
    assert len(rec.gt_points) == 3
    _rec([[5.0 - GT_SPAN_TOLERANCE_S, 0, 0], [15.0 + GT_SPAN_TOLERANCE_S, 9, 0]])
    with pytest.raises(DataError, match="1 after its end"):
        _rec([[5.0, 0, 0], [15.0 + GT_SPAN_TOLERANCE_S + 0.01, 9, 0]])


def test_non_finite_points_are_an_error():
    with pytest.raises(DataError, match=r"^walk.txt: gt_points contains NaN or infinite values \(1 of 2 points\)$"):
        _rec([[5.0, 0, 0], [np.nan, 5, 0]])


def test_replace_validates_too_and_slice_time_keeps_the_points_inside():
    rec = _rec([[5.0, 0, 0], [8.0, 3, 0], [12.0, 7, 0], [14.5, 9, 0]])
    with pytest.raises(DataError, match="outside the IMU span"):
        replace(rec, gt_points=np.array([[5.0, 0, 0], [30.0, 1, 1]]))
    part = rec.slice_time(6.0, 12.5)
    assert part.gt_points[:, 0].tolist() == [5.0, 8.0, 12.0]   # 5.0 within the tolerance of 6.0
    assert rec.slice_time(9.6, 10.3).gt_points.shape == (0, 3)   # 8.0 and 12.0 beyond the 1.5 s


def test_a_reader_names_the_file(tmp_path):
    """The IPIN excerpt (samples 61.23 .. 62.40 s) with a POSI point 10 s after its end: one line naming it."""
    f = tmp_path / "late_posi.txt"
    shutil.copy(FIX / "ipin_excerpt.txt", f)
    with open(f, "a") as g:
        g.write("POSI;72.4000;2;49.461326433032;11.110964442580;0;100\n")
    with pytest.raises(DataError, match=rf"^{f}: 1 of 2 ground-truth points lie outside the IMU span "
                                        r"61\.230 \.\. 62\.400 s \(1 after its end, by up to 10\.000 s"):
        load_recording(f)
    # the same point inside the span loads
    shutil.copy(FIX / "ipin_excerpt.txt", f)
    with open(f, "a") as g:
        g.write("POSI;62.3000;2;49.461326433032;11.110964442580;0;100\n")
    assert len(load_recording(f).gt_points) == 2
