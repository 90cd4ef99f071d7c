"""Offline RTS smoothing of the Kalman offset filter (``mdr_kf_smooth``, src/pdr/smooth.py)."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.pdr_compare import angle_diff_deg
from src.pdr.config import PDRConfig
from src.pdr.online import StreamingPDR
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk

T0, T1 = 10.0, 20.0


def _biased_walk(bias_rad_s=0.01):
    # +12 uT north / +12 uT west for T0..T1 (the kf coasts on the gyro) and a constant yaw-rate bias
    rec = synthetic_walk(duration_s=35.0, psi0=0.7, disturbance=(T0, T1, (12.0, 12.0, 0.0)),
                         noise={"acc": 0.05, "gyr": 0.002, "mag": 0.2})
    rec.gyr[:, 2] += bias_rad_s
    return rec


def test_smoothing_bridges_a_coast_with_the_field_after_it():
    rec = _biased_walk()
    truth = rec.meta["psi_true"]
    cfg = PDRConfig(heading_mode="absolute", gyro_bias_tau_s=0.0)
    causal = run_pdr(rec, cfg)
    smooth = run_pdr(rec, PDRConfig(**{**cfg.to_dict(), "mdr_kf_smooth": True}))
    during = (rec.t > T0) & (rec.t < T1)
    e_c = np.abs(angle_diff_deg(causal.heading_samples[during], truth[during]))
    e_s = np.abs(angle_diff_deg(smooth.heading_samples[during], truth[during]))
    assert e_c.max() > 3.0                      # coasting on a biased gyro drifts
    assert e_s.max() < 0.6 * e_c.max()          # bridged from both ends
    assert smooth.n_steps == causal.n_steps and np.array_equal(smooth.step_idx, causal.step_idx)
    # the smoothed variance is never above the filtered one
    assert np.all(smooth.heading_var_samples <= causal.heading_var_samples * (1 + 1e-5) + 1e-12)


def test_with_a_huge_drift_density_the_smoother_returns_the_filter():
    # C_k = P / (P + q dt) -> 0: d_s = d_f, and the recomputed step headings equal the kernel's
    rec = _biased_walk()
    cfg = PDRConfig(mdr_kf_drift_dps=1e6)
    a = run_pdr(rec, cfg)
    b = run_pdr(rec, PDRConfig(mdr_kf_drift_dps=1e6, mdr_kf_smooth=True))
    assert np.abs(angle_diff_deg(a.heading, b.heading)).max() < 1e-4
    assert np.abs(angle_diff_deg(a.heading_samples, b.heading_samples)).max() < 1e-4   # deg; P is float32
    np.testing.assert_allclose(a.xy, b.xy, atol=1e-6)


def test_smoothing_is_offline_and_kf_only():
    with pytest.raises(ValueError, match="offline"):
        StreamingPDR(PDRConfig(mdr_kf_smooth=True), 100.0)
    with pytest.raises(ValueError, match="mdr_kf_smooth"):
        PDRConfig(mdr_mode="band", mdr_kf_smooth=True)
    with pytest.raises(ValueError, match="mdr_kf_smooth"):
        PDRConfig(mdr_kf_smooth=True, mdr_kf_rate_rw_dps=0.01)
