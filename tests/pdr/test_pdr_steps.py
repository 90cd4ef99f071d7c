"""Step detection and Weinberg step length on synthetic gaits with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.pipeline import run_pdr
from src.pdr.step_length import calibrate_weinberg_k, weinberg_length
from tests.pdr.synthetic_walk import synthetic_walk


def _expected_range(amp: float, f: float, fs: float, n_window: int) -> float:
    """Peak-to-peak of A cos(w t) after a centred N-sample mean (extremes fall on samples)."""
    w = 2 * np.pi * f / fs
    return 2 * amp * np.sin(n_window * w / 2) / (n_window * np.sin(w / 2))


@pytest.mark.parametrize("vertical", ["attitude", "magnitude"])
def test_sinusoidal_gait_exact_steps_and_weinberg_length(vertical):
    # -A cos(2 pi 1.25 t): maxima at samples 40 + 80 k; 10 s -> maxima 40..920 (12 of them)
    rec = synthetic_walk(duration_s=10.0, fs=100.0, step_freq=1.25, amp=2.0, psi0=0.4)
    cfg = PDRConfig(vertical=vertical, weinberg_k=0.45)
    res = run_pdr(rec, cfg)
    assert res.n_steps == 12
    assert np.array_equal(res.step_idx, 40 + 80 * np.arange(12))
    assert np.allclose(res.step_t, rec.t[res.step_idx])
    d = _expected_range(2.0, 1.25, 100.0, 15)
    # every step after the first spans a full period (one minimum, one maximum)
    assert np.allclose(res.weinberg_range[1:], d, rtol=1e-6)
    assert np.allclose(res.length[1:], 0.45 * d ** 0.25, rtol=1e-6)
    assert np.allclose(res.step_length_var, (0.15 * res.length) ** 2)
    # straight walk along heading 0.4 rad
    assert np.allclose(res.heading, 0.4, atol=1e-3)
    assert np.allclose(np.diff(res.xy, axis=0), res.length[:, None] * np.c_[np.cos(res.heading), np.sin(res.heading)])


def test_step_count_scales_with_frequency_and_threshold():
    for f, expected in [(1.0, 10), (2.0, 20)]:
        rec = synthetic_walk(duration_s=10.0, step_freq=f, amp=2.5)
        # maxima at (k + 1/2) / f; the last one needs 1 sample to its right
        assert run_pdr(rec, PDRConfig(heading_mode="initial")).n_steps == expected
    # amplitude below the threshold: no step
    quiet = synthetic_walk(duration_s=10.0, amp=0.4)
    assert run_pdr(quiet, PDRConfig()).n_steps == 0
    # the same gait with a higher threshold than its smoothed peak: no step
    rec = synthetic_walk(duration_s=10.0, amp=2.0)
    assert run_pdr(rec, PDRConfig(peak_threshold=9.80665 + 2.0)).n_steps == 0


def test_min_step_interval_merges_double_peaks():
    # each "step" has two bumps 0.2 s apart (heel strike / push-off); T_time = 0.35 s counts one
    fs, n = 100.0, 1001
    t = np.arange(n) / fs
    bump = lambda c: 2.5 * np.exp(-0.5 * ((t[:, None] - c) / 0.04) ** 2).sum(axis=1)
    centres = np.arange(0.5, 9.6, 0.8)
    a_v = bump(centres) + 0.8 * bump(centres + 0.2)
    acc = np.column_stack([0 * t, 0 * t, 9.80665 + a_v])
    rec = Recording(t=t, fs=fs, acc=acc)
    assert run_pdr(rec, PDRConfig(heading_mode="initial", min_step_interval_s=0.35)).n_steps == len(centres)
    assert run_pdr(rec, PDRConfig(heading_mode="initial", min_step_interval_s=0.15)).n_steps == 2 * len(centres)
    # the higher bump wins when a later, higher one arrives within T_time
    a_v2 = 0.8 * bump(centres) + bump(centres + 0.2)
    rec2 = Recording(t=t, fs=fs, acc=np.column_stack([0 * t, 0 * t, 9.80665 + a_v2]))
    r2 = run_pdr(rec2, PDRConfig(heading_mode="initial"))
    assert np.allclose(r2.step_t, centres + 0.2, atol=0.011)


def test_weinberg_calibration_closed_form():
    rec = synthetic_walk(duration_s=20.0, amp=2.0)
    res = run_pdr(rec, PDRConfig(weinberg_k=1.0))
    k = calibrate_weinberg_k(rec, known_distance=10.0)
    assert k * np.sum(res.weinberg_range ** 0.25) == pytest.approx(10.0, rel=1e-9)
    res_k = run_pdr(rec, PDRConfig(weinberg_k=k))
    assert res_k.distance == pytest.approx(10.0, rel=1e-9)
    assert np.allclose(weinberg_length([16.0, -1.0], 0.5), [1.0, 0.0])
    with pytest.raises(ValueError):
        calibrate_weinberg_k(rec, known_distance=0.0)


def test_accelerometer_only_recording_counts_steps():
    rec = synthetic_walk(duration_s=10.0)
    acc_only = Recording(t=rec.t, fs=rec.fs, acc=rec.acc)
    res = run_pdr(acc_only, PDRConfig())
    assert res.n_steps == 12 and res.meta["vertical"] == "magnitude"
    assert np.all(res.heading_var == pytest.approx(np.pi ** 2))


def _bumps(t: np.ndarray, centres: np.ndarray, amp: float, width: float = 0.04) -> np.ndarray:
    return amp * np.exp(-0.5 * ((t[:, None] - centres) / width) ** 2).sum(axis=1)


def test_adaptive_threshold_drops_secondary_peaks_outside_t_time():
    # a slow walk (one step per 0.8 s) whose push-off bump comes 0.4 s after the heel strike: farther
    # apart than T_time, above the fixed threshold, but below the midpoint to the walker's peaks
    fs = 100.0
    t = np.arange(1201) / fs
    centres = np.arange(0.5, 11.6, 0.8)
    a_v = _bumps(t, centres, 3.0) + _bumps(t, centres + 0.4, 1.2)
    rec = Recording(t=t, fs=fs, acc=np.column_stack([0 * t, 0 * t, 9.80665 + a_v]))
    fixed = run_pdr(rec, PDRConfig(heading_mode="initial", step_rel_threshold=0.0))
    adaptive = run_pdr(rec, PDRConfig(heading_mode="initial", step_rel_threshold=0.5))
    assert fixed.n_steps == 2 * len(centres)
    # the first step cannot be judged against earlier ones: its secondary peak may count
    assert len(centres) <= adaptive.n_steps <= len(centres) + 1
    assert np.allclose(adaptive.step_t[-10:], centres[-10:], atol=0.011)


def test_adaptive_threshold_forgets_after_a_pause():
    # hard steps, a 5-s stop, then soft steps (peaks 1.0 above g): the soft walk is counted in full
    fs = 100.0
    t = np.arange(2001) / fs
    hard = np.arange(0.5, 6.0, 0.6)
    soft = np.arange(11.0, 19.6, 0.6)
    a_v = _bumps(t, hard, 3.5) + _bumps(t, soft, 1.3)
    rec = Recording(t=t, fs=fs, acc=np.column_stack([0 * t, 0 * t, 9.80665 + a_v]))
    res = run_pdr(rec, PDRConfig(heading_mode="initial", step_rel_threshold=0.5))
    assert res.n_steps == len(hard) + len(soft)
