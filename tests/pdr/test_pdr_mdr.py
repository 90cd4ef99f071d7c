"""Magnetic disturbance rejection: alpha flips on field steps; band vs paper mode; error model;
the offset-filter strategies (kf, qsf, xio with recovery, adaptive magnitude/dip)."""
from __future__ import annotations

import numpy as np
import pytest

from benchmarks.pdr_compare import angle_diff_deg
from src.pdr.config import MDRReference, PDRConfig
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk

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
    # per-step variances are the per-sample model at the step peaks (+ the calibrated floor, in quadrature)
    assert np.allclose(res.heading_var, v[res.step_idx] + np.radians(res.config.heading_std_floor_deg) ** 2)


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


# ---------------------------------------------------------------- offset-filter strategies (default kf)
def _stronger_turned(duration=35.0):
    # +12 uT north and +12 uT west: |m| 48 -> 55.5 uT and the horizontal field turns by ~20 deg
    return _walk((12.0, 12.0, 0.0), duration=duration)


def test_kf_downweights_a_changed_field_and_no_mdr_follows_it():
    rec = _stronger_turned()
    truth = rec.meta["psi_true"]
    kf = run_pdr(rec, PDRConfig())
    plain = run_pdr(rec, PDRConfig(use_mdr=False))
    during = (rec.t > T0 + 1.0) & (rec.t < T1)
    e_kf = np.abs(angle_diff_deg(kf.heading_samples[during], truth[during]))
    e_no = np.abs(angle_diff_deg(plain.heading_samples[during], truth[during]))
    assert e_kf.max() < 3.0
    assert e_no[rec.t[during] > T1 - 3.0].min() > 12.0
    # alpha is the weight relative to an undisturbed sample: ~1 before, ~0 during
    clean = (rec.t > 3.0) & (rec.t < T0)
    assert kf.alpha[clean].mean() > 0.9 and kf.alpha[clean].min() > 0.5
    assert kf.alpha[during].max() < 0.01 and kf.disturbed[during].all()
    assert plain.alpha.min() == 1.0


def test_kf_heading_variance_grows_while_coasting_and_relaxes_after():
    rec = _stronger_turned()
    res = run_pdr(rec, PDRConfig())
    v = res.heading_var_samples
    t = rec.t
    v_clean = v[(t > T0 - 1.0) & (t < T0)].max()
    dur = (t > T0 + 1.0) & (t < T1)
    assert np.all(np.diff(v[dur]) > 0)                      # coasting on the gyro: grows
    # the growth is the configured drift: 0.3 deg/sqrt(s) over ~9 s
    grow = v[dur][-1] - v[dur][0]
    expect = np.radians(PDRConfig().mdr_kf_drift_dps) ** 2 * (t[dur][-1] - t[dur][0])
    assert grow == pytest.approx(expect, rel=0.15)          # (minus the tiny updates at weight < 1e-2)
    assert v[dur][-1] > 5 * v_clean
    assert v[t > T1 + 5.0].max() < 2 * v_clean               # magnetometer back: bounded again
    assert np.allclose(res.heading_var, v[res.step_idx] + np.radians(res.config.heading_std_floor_deg) ** 2)  # + floor


def test_kf_quaternions_carry_the_magnetic_offset():
    from src.pdr.madgwick import forward_heading

    rec = _stronger_turned()
    res = run_pdr(rec, PDRConfig(heading_mode="absolute"))
    psi_q = forward_heading(res.quaternions.astype(float)) + res.heading_offset
    # quaternions are stored as float32 (7 digits): 1e-4 deg (measured 4e-6); a missing offset would be degrees
    assert np.abs(angle_diff_deg(psi_q, res.heading_samples)).max() < 1e-4


def test_qsf_flags_the_field_turning_and_trusts_a_static_field():
    rec = _stronger_turned()
    res = run_pdr(rec, PDRConfig(mdr_mode="qsf", mdr_qsf_deg=2.0, mdr_qsf_window_s=0.5))
    t = rec.t
    onset = (t > T0 - 0.1) & (t < T0 + 0.6)
    assert res.disturbed[onset].any()                        # the field direction changes in the gyro frame
    assert res.disturbed[(t > 3.0) & (t < T0 - 0.2)].mean() < 0.05
    assert res.disturbed[(t > T0 + 1.0) & (t < T1 - 0.1)].mean() < 0.05   # quasi-static again (though disturbed)


def test_xio_rejects_then_recovery_trigger_resets_to_the_magnetometer():
    rec = _walk((12.0, 12.0, 0.0), duration=60.0)           # disturbance 10-20 s
    cfg = PDRConfig(mdr_mode="xio", mdr_xio_deg=10.0, mdr_recover_s=5.0)
    res = run_pdr(rec, cfg)
    t = rec.t
    truth = rec.meta["psi_true"]
    rejected = res.alpha == 0
    assert rejected[(t > T0 + 0.5) & (t < T0 + 4.5)].all()    # rejected while the error is large ...
    # ... until the recovery trigger (5 s): then the offset is reset onto the (disturbed) field
    e = np.abs(angle_diff_deg(res.heading_samples, truth))
    assert e[(t > T0 + 1.0) & (t < T0 + 4.5)].max() < 3.0
    assert e[(t > T0 + 6.0) & (t < T1)].min() > 12.0
    norec = run_pdr(rec, PDRConfig(mdr_mode="xio", mdr_xio_deg=10.0, mdr_recover_s=0.0))
    e2 = np.abs(angle_diff_deg(norec.heading_samples, truth))
    assert e2[(t > T0 + 1.0) & (t < T1)].max() < 3.0          # without the trigger it keeps coasting


def test_magdip_adaptive_reference_follows_a_slow_change():
    from dataclasses import replace as dc_replace

    base = _walk((0.0, 0.0, 0.0), duration=60.0)
    # the field weakens slowly by 15 % (48 -> 40.8 uT) between 10 and 50 s, direction unchanged
    scale = 1.0 - 0.15 * np.clip((base.t - 10.0) / 40.0, 0.0, 1.0)
    rec = dc_replace(base, mag=base.mag * scale[:, None])
    fixed = run_pdr(rec, PDRConfig(mdr_mode="magdip", mdr_t_m=3.0, mdr_ref_tau_s=0.0))
    adapt = run_pdr(rec, PDRConfig(mdr_mode="magdip", mdr_t_m=3.0, mdr_ref_tau_s=5.0))
    late = rec.t > 40.0
    assert fixed.disturbed[late].all()                       # > 3 uT from the reference learned at the start
    assert not adapt.disturbed[rec.t > 3.0].any()            # the reference follows the slow change


def test_streaming_equals_batch_for_each_strategy():
    from src.pdr.online import StreamingPDR

    rec = _stronger_turned(duration=25.0)
    for mode in ("kf", "qsf", "xio", "magdip", "kf+qsf"):
        cfg = PDRConfig(mdr_mode=mode, mdr_recover_s=3.0, mdr_rate_tau_s=20.0, mdr_ref_tau_s=5.0,
                        mdr_kf_rate_rw_dps=0.01 if mode == "kf+qsf" else 0.0)
        b = run_pdr(rec, cfg)
        s = StreamingPDR(cfg, rec.fs, start_t=b.start_t, heading_offset=b.heading_offset)
        steps = []
        for a in range(0, rec.n, 37):
            steps += s.push(rec.t[a:a + 37], rec.acc[a:a + 37], rec.gyr[a:a + 37], rec.mag[a:a + 37])
        steps += s.finish()
        assert [x.idx for x in steps] == b.step_idx.tolist(), mode
        assert np.array_equal([x.heading for x in steps], b.heading), mode
        assert np.array_equal([x.heading_var for x in steps], b.heading_var), mode


def test_adaptive_base_variance_trusts_a_noisy_compass_less_and_leaves_a_clean_one_alone():
    """mdr_kf_adapt_tau_s: the base variance follows the walk's own innovations (never below the floor)."""
    def run(mag_noise, tau):
        rec = synthetic_walk(duration_s=90.0, psi0=0.7, yaw_rate=0.0, seed=1,
                             noise={"acc": 0.05, "gyr": 0.002, "mag": mag_noise})
        res = run_pdr(rec, PDRConfig(mdr_kf_adapt_tau_s=tau, heading_mode="absolute"))
        late = rec.t > 30.0
        err = angle_diff_deg(res.heading_samples[late], rec.meta["psi_true"][late])
        return res, late, float(np.sqrt(np.mean(err ** 2)))

    clean_fixed, late, _ = run(0.2, 0.0)
    clean_adapt, _, _ = run(0.2, 60.0)
    # a clean compass agrees with the gyro: the running innovation stays under the floor, nothing changes
    np.testing.assert_array_equal(clean_adapt.heading_samples, clean_fixed.heading_samples)
    noisy_fixed, late, rms_fixed = run(6.0, 0.0)
    noisy_adapt, _, rms_adapt = run(6.0, 60.0)
    # a noisy one (6 uT per sample ~ 17 deg of heading) gets less weight, and the heading is steadier
    assert noisy_adapt.alpha[late].mean() < 0.6 * noisy_fixed.alpha[late].mean()
    assert rms_adapt < 0.75 * rms_fixed
    with pytest.raises(ValueError, match="mdr_kf_adapt_tau_s"):
        PDRConfig(mdr_kf_adapt_tau_s=-1.0).validate()
