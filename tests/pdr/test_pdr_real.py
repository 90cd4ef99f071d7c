"""MDR-PDR on the real recordings in ../shared/data/imu (skipped when absent).

The thresholds are the issue's acceptance criteria; the measured values are in the report and
printed by benchmarks/bench_pdr.py.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from src.imu import load_recording
from benchmarks.pdr_compare import ahrs_madgwick, compare_disturbance_flags, flag_overlap, imufusion_run
from src.pdr.config import DEFAULT_WEINBERG_K, PDRConfig
from src.pdr.evaluate import evaluate_pdr
from src.pdr.madgwick import ecompass_quaternion, madgwick_filter
from src.pdr.pipeline import run_pdr
from src.pdr.step_length import calibrate_weinberg_k_segments

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "imu"
pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="../shared/data/imu not present")
IPIN = DATA / "ipin2023" / "IPIN2023_T3_TrainingTrial01_repetition01.txt"
NUREMBERG_DECLINATION = 3.5


def _need(p: Path) -> Path:
    if not p.exists():
        pytest.skip(f"{p} not present")
    return p


@pytest.fixture(scope="module")
def ipin():
    return load_recording(_need(IPIN))


def test_aymdi_loop_steps_distance_closure():
    rec = load_recording(_need(DATA / "aymdi-loop"), gt_steps=168, gt_distance=116.0, gt_closed_loop=True)
    res = run_pdr(rec, PDRConfig())         # default K comes from the IPIN walk, not from this one
    ev = evaluate_pdr(res, rec)
    assert abs(ev["step_count_error"]) <= 2, ev
    assert abs(ev["distance_error_pct"]) <= 8.0, ev
    assert ev["loop_closure_pct"] <= 3.0, ev


def test_oxford_step_counts_same_parameters():
    d = _need(DATA / "oxford-stepcounter")
    cfg = PDRConfig()
    for pattern in ("user1_hand_*.csv", "user1_frontpocket_*.csv"):
        rec = load_recording(next(d.glob(pattern)))
        ev = evaluate_pdr(run_pdr(rec, cfg), rec)
        assert abs(ev["step_count_error_pct"]) <= 1.0, (pattern, ev)


def test_default_weinberg_k_comes_from_the_ipin_walk(ipin):
    k = calibrate_weinberg_k_segments(run_pdr(ipin, PDRConfig()), ipin.gt_points)
    assert k == pytest.approx(DEFAULT_WEINBERG_K, abs=0.01)


@pytest.mark.parametrize("heading_mode", ["absolute", "gt_segment"])
def test_ipin_mdr_not_worse_than_plain_pdr(ipin, heading_mode):
    # The band detector (pdr=band, the previous default) was tuned on this log, and it holds here; it
    # does NOT carry over to the other routes (see test_pdr_crossval.py for the cross-validated
    # figures of the current default on ipin2023/more/).
    cfg = PDRConfig.preset("band", heading_mode=heading_mode, declination_deg=NUREMBERG_DECLINATION)
    res_mdr, res_plain = run_pdr(ipin, cfg), run_pdr(ipin, replace(cfg, use_mdr=False))
    mdr, plain = evaluate_pdr(res_mdr, ipin), evaluate_pdr(res_plain, ipin)
    # use_mdr is not a no-op in either direction: the magnetometer rejection turns the headings (median
    # 6.9 deg absolute, 18.9 deg gt_segment), so "<=" below cannot pass with two identical runs
    assert len(res_mdr.heading) == len(res_plain.heading)
    turn = np.abs(np.angle(np.exp(1j * (res_mdr.heading - res_plain.heading))))
    assert np.degrees(np.median(turn)) > 2.0
    # 14 POSI points: the first is the start (error 0 by construction, never scored), 13 after it
    assert len(mdr["point_errors_m"]) == 13 and min(mdr["point_errors_m"]) > 0.0
    assert mdr["p75_error_m"] <= plain["p75_error_m"], (mdr["p75_error_m"], plain["p75_error_m"])
    assert mdr["p75_error_m"] < 8.0


def test_xio_disturbance_flags_vs_imufusion():
    rec = load_recording(_need(DATA / "xio-fusion" / "sensor_data.csv"))
    res = run_pdr(rec, PDRConfig.preset("band", heading_mode="absolute"))   # pdr=band
    # the detector fires on the stretch where the field weakens (|m| 43.6 -> ~38 uT, ~101-116 s)
    long = [(a, b) for a, b in compare_disturbance_flags(rec, res, imufusion_run(rec))["mdr_intervals_s"] if b - a > 2]
    assert len(long) == 1 and 100 < long[0][0] < 103 and 114 < long[0][1] < 118
    # README setting (magnetic_rejection=10, 5 s timeout): imufusion rejects for 5 s, then gives up
    ifu = imufusion_run(rec, magnetic_rejection=10.0, rejection_timeout_s=5.0)
    t = rec.t
    first = ifu.magnetometer_ignored & (t > 100) & (t < 106)
    assert first.sum() > 400
    assert res.disturbed[first].mean() > 0.7       # most of imufusion's main rejection is flagged too
    # with a timeout longer than the disturbance both flag the same stretch
    ifu30 = imufusion_run(rec, magnetic_rejection=10.0, rejection_timeout_s=30.0)
    s = flag_overlap(res.disturbed, ifu30.magnetometer_ignored)
    assert s["precision"] > 0.9 and s["jaccard"] > 0.6, s


def test_xio_madgwick_matches_ahrs():
    rec = load_recording(_need(DATA / "xio-fusion" / "sensor_data.csv")).slice_time(0, 40)
    q0 = ecompass_quaternion(rec.acc[0], rec.mag[0])
    ours = madgwick_filter(rec.gyr, rec.acc, rec.mag, rec.fs, beta=0.1, q0=q0)
    ref = ahrs_madgwick(rec, beta=0.1, q0=q0)
    ang = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(ours * ref, axis=1)), 0, 1)))
    assert ang.max() < 1.0
