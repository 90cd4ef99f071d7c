"""The PDR kernel's results are pinned: speed work must keep them (bit-identical here; float
rounding at most, across machines).

``tests/fixtures/imu/pdr_reference.npz`` holds the outputs of ``run_pdr`` before the kernel kept
its state in registers (commit b05a241; steps, lengths, headings, positions, variances, and every
100th sample of alpha / headings / quaternions / field), for six heading filters on a 60-s
synthetic walk with a magnetic disturbance and on the committed IPIN excerpt.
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
    np.testing.assert_array_equal(res.step_idx, reference[f"{key}/step_idx"])
    assert res.n_steps == len(reference[f"{key}/length"])
    for k in ("length", "heading", "xy", "heading_var"):
        np.testing.assert_allclose(getattr(res, k), reference[f"{key}/{k}"], rtol=1e-9, atol=1e-12, err_msg=k)
    np.testing.assert_array_equal(res.alpha[::100] > 0, reference[f"{key}/alpha"] > 0)
    for k in ("alpha", "heading_samples", "heading_var_samples", "quaternions", "mdr_m", "mdr_i"):
        np.testing.assert_allclose(getattr(res, k)[::100], reference[f"{key}/{k}"], rtol=1e-9, atol=1e-12, err_msg=k)
    if rec_name == "synthetic":
        assert res.n_steps > 50                  # the reference is a real walk, not an empty result
