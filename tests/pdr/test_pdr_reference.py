"""The PDR kernel's results are pinned: speed work must keep them within rounding noise.

``tests/fixtures/imu/pdr_reference.npz`` holds the outputs of ``run_pdr`` before the kernel kept
its state in registers (commit b05a241; steps, lengths, headings, positions, variances, and every
100th sample of alpha / headings / quaternions / field), for six heading filters on a 60-s
synthetic walk with a magnetic disturbance and on the committed IPIN excerpt.

Bit-identical up to the 10 M samples/s work (issue 10); since then (polynomial atan2 / sin / cos
within a few ulp, one division and products instead of four divisions, float32 per-sample
diagnostics) the tolerances below. Why rounding shows at all: Madgwick's gradient step is
*normalised*, ``beta * grad / |grad|``; at the first sample the e-compass start satisfies both
objectives to ~1e-16, so the step's direction (length ``beta_init dt`` = 0.01 rad) is set by
rounding. Hence 0.02 rad on the per-sample headings / quaternions during the first second
(``init_s``, gain ``beta_init``) and 1e-3 after it (measured: <= 6e-5 rad), steps exactly the
same samples, step headings within 1e-3 rad (measured <= 2e-4), positions within 1 mm (<= 0.3 mm).
The float32 diagnostics (alpha, variance, field, inclination) carry 7 digits; alpha and the
offset-filter variance depend on the attitude through the field-direction change (measured
relative change <= 3e-3).
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from src.imu import load_recording
from src.pdr.config import PDRConfig
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk

FIX = Path(__file__).resolve().parents[1] / "fixtures" / "imu"
CFGS = {"default": {}, "madgwick_no_mdr": {"mdr_mode": "band", "use_mdr": False},
        "band": {"mdr_mode": "band", "mdr_hold_s": 2.0}, "paper": {"mdr_mode": "paper"},
        "qsf_xio_magdip": {"mdr_mode": "qsf+xio+magdip", "mdr_recover_s": 10.0, "mdr_ref_tau_s": 10.0,
                           "mdr_rate_tau_s": 30.0},
        "kf_rate_gate": {"mdr_kf_rate_rw_dps": 0.01, "mdr_kf_gate": 3.0, "mdr_kf_deg_per_dip_deg": 1.0}}
RECS = {
    "synthetic": lambda: synthetic_walk(duration_s=60.0, psi0=0.3, yaw_rate=0.05,
                                        disturbance=(20.0, 35.0, (5.0, 20.0, 8.0)),
                                        noise={"acc": 0.3, "gyr": 0.01, "mag": 0.5}, seed=3),
    "ipin_excerpt": lambda: load_recording(FIX / "ipin_excerpt.txt.xz"),
}


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a, dtype=float)))


@pytest.fixture(scope="module")
def reference():
    return np.load(FIX / "pdr_reference.npz")


@pytest.mark.parametrize("rec_name", sorted(RECS))
@pytest.mark.parametrize("cfg_name", sorted(CFGS))
def test_results_match_the_pinned_reference(reference, rec_name, cfg_name):
    rec = RECS[rec_name]()
    # the reference predates the adaptive base variance: 0 = the behaviour it pinned
    res = run_pdr(rec, replace(PDRConfig(mdr_kf_adapt_tau_s=0.0), **CFGS[cfg_name]))
    key = f"{rec_name}/{cfg_name}"
    ref = {k.split("/")[-1]: reference[k] for k in reference.files if k.startswith(key + "/")}
    np.testing.assert_array_equal(res.step_idx, ref["step_idx"])
    assert res.n_steps == len(ref["length"])
    np.testing.assert_allclose(res.length, ref["length"], rtol=1e-4, err_msg="length")
    assert np.abs(_wrap(res.heading - ref["heading"])).max(initial=0.0) < 1e-3
    np.testing.assert_allclose(res.xy, ref["xy"], rtol=0, atol=1e-3, err_msg="xy")
    np.testing.assert_allclose(res.heading_var, ref["heading_var"], rtol=1e-6, atol=1e-9, err_msg="heading_var")
    np.testing.assert_array_equal(res.alpha[::100] > 0, ref["alpha"] > 0)
    early = (res.t_samples[::100] - res.t_samples[0]) < PDRConfig().init_s
    tol = np.where(early, 0.02, 1e-3)
    assert np.all(np.abs(_wrap(res.heading_samples[::100] - ref["heading_samples"])) < tol)
    q, qr = res.quaternions[::100].astype(float), ref["quaternions"]
    assert np.all(np.minimum(np.abs(q - qr).max(axis=1), np.abs(q + qr).max(axis=1)) < tol)
    for k in ("alpha", "heading_var_samples"):
        np.testing.assert_allclose(getattr(res, k)[::100], ref[k], rtol=1e-2, atol=1e-9, err_msg=k)
    np.testing.assert_allclose(res.mdr_m[::100], ref["mdr_m"], rtol=1e-6, err_msg="mdr_m")
    if cfg_name == "default":   # the Kalman offset filter without the dip term never reads the inclination
        assert np.isnan(res.mdr_i).all()
    else:
        np.testing.assert_allclose(res.mdr_i[::100], ref["mdr_i"], rtol=1e-3, atol=1e-4, err_msg="mdr_i")
    if rec_name == "synthetic":
        assert res.n_steps > 50                  # the reference is a real walk, not an empty result
