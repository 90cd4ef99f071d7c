"""Semi-real ablation: synthetic walk end-to-end, and the real IPIN recording when present."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from src.localization.semireal import SimConfig, run_semireal, simulate_candidates, trim_pdr
from src.fusion.kalman import FusionConfig, default_config, paper_config

from tests.fusion._synth import make_pdr

REPO = Path(__file__).resolve().parents[2]
IPIN = REPO / "../shared/data/imu/ipin2023/IPIN2023_T3_TrainingTrial01_repetition01.txt"


def _walk(n=300, seed=0):
    """True walk with two turns; PDR with a heading drift growing to 0.1 rad and a 5 % length error."""
    rng = np.random.default_rng(seed)
    head = np.concatenate([np.zeros(n // 3), np.full(n // 3, np.pi / 2), np.full(n - 2 * (n // 3), np.pi)])
    L = rng.uniform(0.6, 0.8, n)
    truth = make_pdr(L, head, 0.0, dt=0.6, t0=5.0)
    pdr = make_pdr(L * 1.05, head + np.linspace(0, 0.1, n), 0.01, dt=0.6, t0=5.0)
    idx = np.arange(10, n, 10)
    gt = np.c_[truth.step_t[idx], truth.xy[idx + 1]]
    return truth, pdr, gt


def test_simulated_candidates_follow_p():
    rng = np.random.default_rng(0)
    cfg = SimConfig(p=0.7)
    places = rng.uniform(-30, 30, (10, 2))
    ranks = []
    for _ in range(400):
        c, r = simulate_candidates(rng, np.zeros(2), places, cfg, (np.full(2, -50.0), np.full(2, 50.0)))
        assert c.shape == (25, 2)
        ranks.append(r)
        if r == 0:
            assert np.linalg.norm(c[0]) < 5.0
        else:
            assert np.linalg.norm(c[0]) > 1.0
    ranks = np.array(ranks)
    assert 0.62 < np.mean(ranks == 0) < 0.78
    assert np.all((ranks == -1) | (ranks < cfg.true_rank_max))


def test_trim_pdr_reanchors():
    _, pdr, gt = _walk()
    tr = trim_pdr(pdr, gt[0, 0], gt[0, 1:3])
    assert np.all(tr.step_t > gt[0, 0]) and len(tr.length) == np.sum(pdr.step_t > gt[0, 0])
    np.testing.assert_allclose(tr.xy[0], gt[0, 1:3])
    np.testing.assert_allclose(np.diff(tr.xy, axis=0), np.diff(pdr.xy, axis=0)[pdr.step_t > gt[0, 0]], atol=1e-9)


def test_semireal_synthetic_ges_beats_top1_and_pdr():
    _, pdr, gt = _walk()
    res = run_semireal({"MDR-PDR": pdr}, gt, SimConfig(p=0.6), FusionConfig(gamma=2.5), seeds=range(8))
    m = res["methods"]
    assert set(m) == {"MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)",
                      "PDR-VPR (top1, white model)", "PDR-VPR (GES, white model)",
                      "PDR-VPR (EKF)", "PDR-VPR (EKF, one track)", "PDR-VPR (PF)", "PDR-VPR (EKF + RTS, offline)"}
    # the heading drift and length error are what the extended state corrects
    assert m["PDR-VPR (EKF)"]["p75_mean"] < m["PDR-VPR (GES)"]["p75_mean"]
    assert m["PDR-VPR (PF)"]["p75_mean"] < m["MDR-PDR"]["p75_mean"]
    assert m["PDR-VPR (EKF + RTS, offline)"]["p75_mean"] < m["PDR-VPR (EKF)"]["p75_mean"]
    assert len(m["PDR-VPR (GES)"]["p75_per_seed"]) == 8
    assert len(m["MDR-PDR"]["errors"]) == 8 * len(res["held_out"])
    assert m["PDR-VPR (GES)"]["p75_mean"] < m["PDR-VPR (top1)"]["p75_mean"]
    assert m["PDR-VPR (GES)"]["p75_mean"] < m["MDR-PDR"]["p75_mean"]
    assert m["PDR-VPR (GES, white model)"]["p75_mean"] < m["PDR-VPR (top1, white model)"]["p75_mean"]
    only = run_semireal({"MDR-PDR": pdr}, gt, SimConfig(p=0.6), paper_config(heading_error="white"), seeds=range(2),
                        extended=False)
    assert "PDR-VPR (GES, white model)" not in only["methods"]
    assert 0.3 < res["rank1_correct_rate"] < 0.9
    assert res["ges_used_right_place_rate"] > 0.5


def _ipin_available() -> bool:
    if not IPIN.exists():
        return False
    try:
        import src.imu.loader  # noqa: F401
        import src.pdr.pipeline  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.skipif(not _ipin_available(), reason="IPIN recording (../shared) or src.pdr not available")
def test_ipin_semireal_end_to_end(tmp_path):
    from src.localization.semireal import run_recording

    rep = run_recording(IPIN, tmp_path, default_config(gamma=2.5), SimConfig(p=0.7), seeds=20, ps=(0.7,))
    m = rep["main"]["methods"]
    for name in ("PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (GES)", "PDR-VPR (EKF)", "PDR-VPR (EKF, one track)",
                 "PDR-VPR (PF)"):
        assert np.isfinite(m[name]["p75_mean"])
    # the default fusion beats both pure PDRs on this walk (issue 11); the paper's GES is the better
    # method on this one log since the F3 defaults (chosen on Trials 01-04 and real-retrieval walks; 6.1 m
    # against 7.1 m), the sixteen-log mean is in the README table
    assert m["PDR-VPR (EKF)"]["p75_mean"] < min(m["PDR"]["p75_mean"], m["MDR-PDR"]["p75_mean"])
    assert "| oracle |" in rep["table"] and set(rep["sweep"]) == {"0.7", "1"}
    saved = json.loads((tmp_path / "ablation.json").read_text())
    assert saved["main"]["methods"]["PDR-VPR (GES)"]["p75_mean"] == pytest.approx(m["PDR-VPR (GES)"]["p75_mean"])
    assert (tmp_path / "error_cdf.png").read_bytes()[:4] == b"\x89PNG"
    # a rerun without figures into the same folder leaves no figure of the previous run beside its table
    run_recording(IPIN, tmp_path, default_config(gamma=2.5), SimConfig(p=0.7), seeds=2, ps=(0.7,), plots=False)
    assert not (tmp_path / "error_cdf.png").exists() and not (tmp_path / "trajectories.png").exists()
    assert json.loads((tmp_path / "ablation.json").read_text())["main"]["seeds"] == [0, 1]


def test_paper_or_pf_fusion_keeps_the_default_extended_rows():
    """With fusion=paper (or pf) the "PDR-VPR (EKF)" row is still the default two-track bank with the run's
    fix std (ext_fusion), not a copy of the one-track row; with fusion=pf the PF row is the composed pf."""
    from dataclasses import replace

    from src.fusion.kalman import pf_config

    truth, pdr, gt = _walk()
    alt = make_pdr(pdr.length, pdr.heading - np.linspace(0, 0.2, len(pdr.length)), 0.01, dt=0.6, t0=5.0)
    pdrs = {"PDR": alt, "MDR-PDR": pdr}
    sim = SimConfig(p=0.6)
    ext = default_config(obs_std=1.0)
    ref = run_semireal(pdrs, gt, sim, ext, seeds=range(3), compare_white=False)["methods"]
    for fusion in (paper_config(), replace(pf_config(particles=200), obs_std=1.0)):
        m = run_semireal(pdrs, gt, sim, fusion, seeds=range(3), compare_white=False, ext_fusion=ext)["methods"]
        assert m["PDR-VPR (EKF)"]["p75_mean"] == ref["PDR-VPR (EKF)"]["p75_mean"]
        assert m["PDR-VPR (EKF, one track)"]["p75_mean"] == ref["PDR-VPR (EKF, one track)"]["p75_mean"]
    assert ref["PDR-VPR (EKF)"]["p75_mean"] != ref["PDR-VPR (EKF, one track)"]["p75_mean"]
    pf_row = m["PDR-VPR (PF)"]["p75_mean"]
    assert pf_row != ref["PDR-VPR (PF)"]["p75_mean"]      # 200 particles of the composed pf, not the default 1,000
