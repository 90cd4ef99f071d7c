"""Offline two-track blend of the MDR and no-MDR headings (``mdr_blend_nomdr``, src/pdr/blend.py)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks.pdr_compare import angle_diff_deg
from src.pdr.blend import blend_angles
from src.pdr.config import PDRConfig
from src.pdr.crossval import GRIDS, families_of
from src.pdr.online import StreamingPDR
from src.pdr.pipeline import run_pdr
from tests.pdr.synthetic_walk import synthetic_walk

T0, T1 = 10.0, 25.0
BASE = dict(heading_mode="absolute", gyro_bias_tau_s=0.0)


def _walk(bias_rad_s: float):
    # a disturbance for T0..T1 that the Madgwick MARG filter follows (error one way) while the kf
    # rejects it and coasts on a biased gyro (error the other way)
    rec = synthetic_walk(duration_s=35.0, psi0=0.7, disturbance=(T0, T1, (12.0, 12.0, 0.0)),
                         noise={"acc": 0.05, "gyr": 0.002, "mag": 0.2})
    rec.gyr[:, 2] += bias_rad_s
    return rec


def test_blend_beats_both_tracks_when_their_errors_are_opposite():
    rec = _walk(0.03)
    truth = rec.meta["psi_true"]
    during = (rec.t > T0) & (rec.t < T1)
    mdr = run_pdr(rec, PDRConfig(**BASE))
    nomdr = run_pdr(rec, PDRConfig(**BASE, mdr_mode="band", use_mdr=False))
    blend = run_pdr(rec, PDRConfig(**BASE, mdr_blend_nomdr=0.5))
    e = {k: angle_diff_deg(r.heading_samples[during], truth[during]) for k, r in
         (("mdr", mdr), ("nomdr", nomdr), ("blend", blend))}
    assert np.mean(e["mdr"]) > 5.0 and np.mean(e["nomdr"]) < -5.0       # the premise: opposite errors
    worst = {k: np.abs(v).max() for k, v in e.items()}
    assert worst["blend"] < 0.5 * min(worst["mdr"], worst["nomdr"])
    # the steps (times, lengths) are the MDR track's; only the heading changes
    assert np.array_equal(blend.step_idx, mdr.step_idx)
    np.testing.assert_allclose(blend.length, mdr.length)
    # the blended per-sample heading is the weighted circular mean of the two tracks' headings
    want = blend_angles(mdr.heading_samples, nomdr.heading_samples, 0.5)
    assert np.abs(angle_diff_deg(blend.heading_samples, want)).max() < 1e-3
    # the step headings come from the blended samples, so the track moves with them
    assert np.linalg.norm(blend.xy - mdr.xy, axis=1).max() > 0.1


@pytest.mark.parametrize("smooth", [False, True])
def test_weight_one_is_the_no_mdr_heading_and_off_is_unchanged(smooth):
    rec = _walk(0.01)
    mdr = run_pdr(rec, PDRConfig(**BASE, mdr_kf_smooth=smooth))
    nomdr = run_pdr(rec, PDRConfig(**BASE, mdr_mode="band", use_mdr=False))
    one = run_pdr(rec, PDRConfig(**BASE, mdr_kf_smooth=smooth, mdr_blend_nomdr=1.0))
    assert np.abs(angle_diff_deg(one.heading_samples, nomdr.heading_samples)).max() < 1e-3
    assert np.array_equal(one.step_idx, mdr.step_idx)
    off = run_pdr(rec, PDRConfig(**BASE, mdr_kf_smooth=smooth, mdr_blend_nomdr=0.0))
    np.testing.assert_array_equal(off.xy, mdr.xy)
    # the blend belongs to MDR-PDR: without MDR the option does nothing
    a = run_pdr(rec, PDRConfig(**BASE, use_mdr=False))
    b = run_pdr(rec, PDRConfig(**BASE, use_mdr=False, mdr_blend_nomdr=0.5))
    np.testing.assert_array_equal(a.xy, b.xy)


def test_blend_config_errors_and_streaming_refusal():
    for bad in (-0.1, 1.5, float("nan"), True):
        with pytest.raises(ValueError, match="mdr_blend_nomdr"):
            PDRConfig(mdr_blend_nomdr=bad)
    with pytest.raises(ValueError, match="offline two-track"):
        StreamingPDR(PDRConfig(mdr_blend_nomdr=0.5), 100.0)
    StreamingPDR(PDRConfig(mdr_blend_nomdr=0.5, use_mdr=False), 100.0)   # off without MDR: allowed


def test_blend_grid_is_its_own_family_on_top_of_the_smoother_grid():
    g, s = GRIDS["nested_mdr_blend"], GRIDS["nested_mdr_smooth"]
    assert g[: len(s)] == s and len(g) == len(s) + 36
    fam = families_of(g)
    assert len(fam["blend"]) == 36 and all(g[i]["mdr_kf_smooth"] for i in fam["blend"])
    assert sorted({g[i]["mdr_blend_nomdr"] for i in fam["blend"]}) == [0.25, 0.5, 0.75]


def test_variance_weighted_blend_leans_on_the_no_mdr_heading_mid_coast():
    rec = _walk(0.03)
    cfg = dict(BASE, mdr_kf_smooth=True, mdr_kf_drift_dps=1.0)
    mdr = run_pdr(rec, PDRConfig(**cfg))
    nomdr = run_pdr(rec, PDRConfig(**BASE, mdr_mode="band", use_mdr=False))
    s = 1.0
    vb = run_pdr(rec, PDRConfig(**cfg, mdr_blend_std_deg=s))
    p = mdr.heading_var_samples.astype(np.float64)
    wk = p / (p + np.radians(s) ** 2)
    want = blend_angles(mdr.heading_samples, nomdr.heading_samples, wk)
    assert np.abs(angle_diff_deg(vb.heading_samples, want)).max() < 1e-3
    # the smoother's variance peaks in the middle of the coast: the weight of the no-MDR heading too
    t = rec.t
    mid = np.abs(t - 0.5 * (T0 + T1)) < 1.0
    edge = (t > 2.0) & (t < T0 - 1.0)
    assert wk[mid].mean() > 0.5 > wk[edge].mean() + 0.2
    np.testing.assert_allclose(vb.heading_var_samples, p * np.radians(s) ** 2 / (p + np.radians(s) ** 2), rtol=1e-5)
    # limits: a huge no-MDR std keeps the MDR heading, a tiny one gives the no-MDR heading
    big = run_pdr(rec, PDRConfig(**cfg, mdr_blend_std_deg=1e4))
    assert np.abs(angle_diff_deg(big.heading_samples, mdr.heading_samples)).max() < 1e-2
    tiny = run_pdr(rec, PDRConfig(**cfg, mdr_blend_std_deg=1e-4))
    assert np.abs(angle_diff_deg(tiny.heading_samples, nomdr.heading_samples)).max() < 1e-2


def test_variance_blend_config_errors_and_grid():
    for bad in (-1.0, float("inf"), True):
        with pytest.raises(ValueError, match="mdr_blend_std_deg"):
            PDRConfig(mdr_blend_std_deg=bad)
    with pytest.raises(ValueError, match="exclude each other"):
        PDRConfig(mdr_blend_std_deg=1.0, mdr_blend_nomdr=0.5)
    with pytest.raises(ValueError, match="offline two-track"):
        StreamingPDR(PDRConfig(mdr_blend_std_deg=1.0), 100.0)
    g, b = GRIDS["nested_mdr_blend_var"], GRIDS["nested_mdr_blend"]
    assert g[: len(b)] == b and len(g) == len(b) + 36
    fam = families_of(g)
    assert sorted({g[i]["mdr_blend_std_deg"] for i in fam["blend_var"]}) == [0.25, 0.5, 1.0]


MORE = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "imu" / "ipin2023" / "more"


@pytest.mark.slow
@pytest.mark.skipif(not MORE.is_dir(), reason="../shared/data/imu/ipin2023/more not present")
def test_nested_figures_with_the_blend():
    """Regression guard (python -m src.pdr.crossval nested=true grid=nested_mdr_blend_var): nested
    MDR-PDR 3.25 m (fixed-weight blend alone, grid nested_mdr_blend: 3.20 m) against 3.83 m without
    MDR when written; the all-logs choice is the pdr=kf_blend preset."""
    from dataclasses import replace

    from omegaconf import OmegaConf

    from src.imu import load_recording
    from src.pdr.crossval import IPIN_DECLINATION_DEG, choose_nested_on_all, nested_crossvalidate, score_matrix

    recs = [load_recording(p) for p in sorted(MORE.glob("*.txt.xz"))]
    names = [r.name for r in recs]
    base = PDRConfig(heading_mode="absolute", declination_deg=IPIN_DECLINATION_DEG)
    nomdr = nested_crossvalidate(score_matrix(recs, GRIDS["nested_nomdr"], base), names, GRIDS["nested_nomdr"])
    cands = GRIDS["nested_mdr_blend_var"]
    m = score_matrix(recs, cands, base)
    n_blend = len(GRIDS["nested_mdr_blend"])
    fixed = nested_crossvalidate(m[:n_blend], names, cands[:n_blend])
    both = nested_crossvalidate(m, names, cands)
    assert set(fixed.family) <= {"blend", "kf"} and fixed.family.count("blend") >= 10
    assert 3.0 < fixed.mean < 3.4 and fixed.mean < 0.9 * nomdr.mean
    assert 3.0 < both.mean < 3.45 and both.mean < 0.9 * nomdr.mean
    fam, best = choose_nested_on_all(m, names, cands)
    preset = OmegaConf.load(Path(__file__).resolve().parents[2] / "conf" / "pdr" / "kf_blend.yaml")
    want = {k: v for k, v in OmegaConf.to_container(preset).items() if k != "defaults"}
    assert fam == "blend" and replace(PDRConfig(), **best) == replace(PDRConfig(), **want)
