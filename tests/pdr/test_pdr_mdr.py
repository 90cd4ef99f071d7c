"""Magnetic disturbance rejection: alpha flips on field steps; band vs paper mode; error model;
the offset-filter strategies (kf, qsf, xio with recovery, adaptive magnitude/dip)."""
from __future__ import annotations

import numpy as np
import pytest

from src.pdr.compare import angle_diff_deg
from src.pdr.config import MDRReference, PDRConfig
from src.pdr.pipeline import run_pdr
from src.pdr.synthetic import synthetic_walk

T0, T1 = 10.0, 20.0
BAND = {"mdr_mode": "band", "mdr_hold_s": 2.0}   # the Madgwick-MARG band detector (pdr=band)


def _walk(d, duration=35.0, noise=True):
    return synthetic_walk(duration_s=duration, psi0=0.7, yaw_rate=0.0, disturbance=(T0, T1, d),
                          noise={"acc": 0.05, "gyr": 0.002, "mag": 0.2} if noise else None)


def test_reference_learned_from_static_start():
    rec = _walk((0.0, 0.0, 12.0))
    res = run_pdr(rec, PDRConfig(**BAND))
    ref = res.mdr_reference
    assert ref.source == "static" and ref.t0 == 0.0
    assert ref.m_ref == pytest.approx(48.0, abs=0.3)
    assert np.degrees(ref.i_ref) == pytest.approx(65.0, abs=0.5)


def test_field_step_flips_alpha_band_mode():
    rec = _walk((0.0, 0.0, 12.0))   # weaker and flatter field: |m| 48 -> 37.5 uT, dip 65 -> 57 deg
    cfg = PDRConfig(mdr_mode="band", mdr_window_s=1.0, mdr_hold_s=2.0)
    res = run_pdr(rec, cfg)
    t = rec.t
    before = (t > 3.0) & (t < T0)
    during = (t > T0 + 0.6) & (t < T1)
    assert res.disturbed[during].all() and res.alpha[during].max() == 0.0
    assert not res.disturbed[before].any() and res.alpha[before].min() == 1.0
    # recovery: the trailing mean re-enters the band within the window length
    t_end = t[np.flatnonzero(res.disturbed)[-1]]
    assert T1 < t_end < T1 + 1.0
    # the hold keeps rejecting for mdr_hold_s after the field is back in the band
    assert res.alpha[(t > t_end) & (t < t_end + 1.95)].max() == 0.0
    assert res.alpha[t > t_end + 2.05].min() == 1.0
    # onset: the 1 s trailing mean leaves the 5 uT band once ~half the window is disturbed
    first = t[np.argmax(res.disturbed & (t > T0))]
    assert T0 + 0.3 < first < T0 + 0.6


def test_paper_mode_is_one_sided():
    weaker = _walk((0.0, 0.0, 12.0))    # |m| and I both decrease
    stronger = _walk((0.0, 0.0, -12.0))  # |m| 48 -> 59.6 uT, dip up
    during = lambda r: (r.t > T0 + 1.2) & (r.t < T1)
    band_w = run_pdr(weaker, PDRConfig(mdr_mode="band"))
    paper_w = run_pdr(weaker, PDRConfig(mdr_mode="paper"))
    assert band_w.disturbed[during(weaker)].all()
    assert not paper_w.disturbed[during(weaker)].any()     # |m| < T_m and I < T_I still hold
    paper_s = run_pdr(stronger, PDRConfig(mdr_mode="paper"))
    assert paper_s.disturbed[during(stronger)].all()
    # explicit absolute bounds: |m| < 40 uT accepts the weak (37.5 uT) stretch, rejects the 48 uT rest
    paper_abs = run_pdr(weaker, PDRConfig(mdr_mode="paper", mdr_paper_t_m=40.0, mdr_paper_t_i_deg=80.0))
    assert not paper_abs.disturbed[during(weaker)].any()
    assert paper_abs.disturbed[(weaker.t > 3) & (weaker.t < T0)].all()


def test_inclination_change_alone_flips_alpha():
    # rotate the field in its vertical plane by 15 deg with the magnitude unchanged
    b = 48.0 * np.array([np.cos(np.radians(65)), 0, -np.sin(np.radians(65))])
    b2 = 48.0 * np.array([np.cos(np.radians(50)), 0, -np.sin(np.radians(50))])
    rec = _walk(tuple(b2 - b))
    res = run_pdr(rec, PDRConfig(**BAND))
    during = (rec.t > T0 + 1.0) & (rec.t < T1)
    assert np.allclose(res.mdr_m[during], 48.0, atol=0.5)
    assert res.disturbed[during].all()


def test_mdr_keeps_heading_through_a_heading_disturbance_and_ablation_does_not():
    rec = _walk((5.0, 25.0, 10.0))   # horizontal field rotated by ~50 deg
    truth = rec.meta["psi_true"]
    mdr = run_pdr(rec, PDRConfig(use_mdr=True, **BAND))
    nomdr = run_pdr(rec, PDRConfig(use_mdr=False, **BAND))
    during = (rec.t > T0 + 3.0) & (rec.t < T1)
    e_mdr = np.abs(angle_diff_deg(mdr.heading_samples[during], truth[during]))
    e_no = np.abs(angle_diff_deg(nomdr.heading_samples[during], truth[during]))
    assert e_mdr.max() < 3.0
    # without MDR the filter follows the disturbed field (at <= 2 beta = 5.7 deg/s)
    late = (rec.t[during] > T1 - 2.0)
    assert e_no[late].min() > 30.0
    # ablation: alpha always 1, the detector still reports the disturbance
    assert nomdr.alpha.min() == 1.0 and nomdr.disturbed[during].all()
    ends = lambda r: r.xy[-1]
    d_mdr = np.hypot(*(ends(mdr) - mdr.distance * np.array([np.cos(0.7), np.sin(0.7)])))
    d_no = np.hypot(*(ends(nomdr) - nomdr.distance * np.array([np.cos(0.7), np.sin(0.7)])))
    assert d_mdr < 0.3 * d_no


def test_heading_variance_grows_while_rejected_and_is_bounded_otherwise():
    rec = _walk((0.0, 0.0, 12.0))
    res = run_pdr(rec, PDRConfig(**BAND))
    v = res.heading_var_samples
    rej = np.flatnonzero(res.alpha == 0)
    rej = rej[rec.t[rej] > 5.0]
    assert np.all(np.diff(v[rej[0]:rej[-1]]) > 0)          # grows monotonically without the magnetometer
    from src.pdr.core import PDRCore
    core = PDRCore(res.config, rec.fs, True, True, res.mdr_reference, rec.acc[0], rec.mag[0], aligned=False)
    r_mag = core.mag_heading_variance()
    clean = (rec.t > 6.0) & (rec.t < T0)
    assert np.all(v[clean] < 1.05 * r_mag) and np.all(v[clean] > 0.95 * r_mag)
    # after the magnetometer is back, the variance relaxes towards R_mag again
    assert v[-1] < v[rej[-1]] and v[-1] == pytest.approx(r_mag, rel=0.05)
    # per-step variances are the per-sample model at the step peaks
    assert np.allclose(res.heading_var, v[res.step_idx])


def test_given_reference_and_config_validation():
    rec = _walk((0.0, 0.0, 12.0), noise=False)
    cfg = PDRConfig(mdr_ref="given", mdr_m_ref=48.0, mdr_i_ref_deg=65.0)
    res = run_pdr(rec, cfg)
    assert res.mdr_reference.source == "given"
    res2 = run_pdr(rec, PDRConfig(), reference=MDRReference(48.0, np.radians(65.0)))
    assert np.array_equal(res.alpha, res2.alpha)
    cfg = PDRConfig(mdr_ref="given", mdr_m_ref=48.0, mdr_i_ref_deg=65.0, **BAND)
    res = run_pdr(rec, cfg)
    res2 = run_pdr(rec, PDRConfig(**BAND), reference=MDRReference(48.0, np.radians(65.0)))
    assert np.array_equal(res.alpha, res2.alpha)
    with pytest.raises(ValueError, match="mdr_m_ref"):
        PDRConfig(mdr_ref="given")
    with pytest.raises(ValueError, match="mdr_mode"):
        PDRConfig(mdr_mode="weird")
    with pytest.raises(ValueError, match="mdr_mode"):
        PDRConfig(mdr_mode="kf+band")
    with pytest.raises(ValueError, match="mdr_recover_s"):
        PDRConfig(mdr_recover_s=-1.0)
    with pytest.raises(ValueError, match="unknown PDRConfig"):
        PDRConfig.from_dict({"_target_": "x", "nope": 1})
    assert PDRConfig.from_dict({"_target_": "src.pdr.config.PDRConfig", "beta": 0.2}).beta == 0.2
