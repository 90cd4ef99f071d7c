"""Fusion core (Algorithm 1): Kalman numbers by hand, GES gate, smoothing, ablation modes."""
from __future__ import annotations

import math

import numpy as np
import pytest

from src.fusion.ges import GESThreshold, ges_thresholds
from src.fusion.kalman import (RANK_NONE, FusionConfig, FusionFilter, Observation, fuse,
                               step_process_noise)

from ._synth import make_pdr, straight_walk


def cfg(**kw) -> FusionConfig:
    base = dict(filter="kf", gate="paper", mode="ges", heading_error="white", gamma=0.5, sigma_l_frac=0.1, obs_std=1.0, init_std=1.0,
                smoothing=1.0)
    base.update(kw)
    return FusionConfig(**base)


def test_predict_update_equal_hand_computed_numbers():
    # P0 = I; step L=1 east, heading var 0.04, sigma_L = 0.1 -> Q = diag(0.01, 0.04)
    # x- = (1, 0), P- = diag(1.01, 1.04); z = (2, 1), R = I
    # K = diag(1.01/2.01, 1.04/2.04); x+ = (1 + 1.01/2.01, 1.04/2.04); P+ = diag(1.01/2.01, 1.04/2.04)
    f = FusionFilter(cfg(), (0.0, 0.0))
    out = f.step(1.0, 0.0, 0.04, [np.array([[2.0, 1.0]])])
    assert out.accepted and out.ranks == [0]
    np.testing.assert_allclose(out.xy, [1.0 + 1.01 / 2.01, 1.04 / 2.04], rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.cov, np.diag([1.01 / 2.01, 1.04 / 2.04]), rtol=0, atol=1e-12)
    # GES: sigma_p^2 = trace(P0) + 0.05 = 2.05 -> T = sqrt(2.05) + 0.5
    assert out.threshold == pytest.approx(math.sqrt(2.05) + 0.5, abs=1e-12)
    # after the update the accumulation restarts at trace(P+)
    assert f.ges.var == pytest.approx(1.01 / 2.01 + 1.04 / 2.04, abs=1e-12)


def test_predict_only_follows_step_and_adds_rotated_noise():
    # heading pi/4: Q = [[(a+b)/2, (a-b)/2], [(a-b)/2, (a+b)/2]] with a = (0.1*2)^2 = 0.04, b = 0.09*4 = 0.36
    f = FusionFilter(cfg(init_std=0.0), (3.0, -1.0))
    out = f.step(2.0, math.pi / 4, 0.09)
    assert not out.accepted
    np.testing.assert_allclose(out.xy, [3.0 + math.sqrt(2), -1.0 + math.sqrt(2)], atol=1e-12)
    np.testing.assert_allclose(out.cov, [[0.2, -0.16], [-0.16, 0.2]], atol=1e-12)
    np.testing.assert_allclose(step_process_noise(2.0, math.pi / 4, 0.09, 0.1), out.cov, atol=1e-15)


def test_full_2x2_update_hand_computed():
    # P- = [[0.2+1, -0.16], [-0.16, 0.2+1]] after a pi/4 step from P0 = I; z - x- = (1, -2), R = 4 I
    f = FusionFilter(cfg(obs_std=2.0, gamma=100.0), (0.0, 0.0))
    x_pred = np.array([math.sqrt(2), math.sqrt(2)])
    out = f.step(2.0, math.pi / 4, 0.09, [x_pred + np.array([[1.0, -2.0]])])
    # S = P- + R = [[5.2, -0.16], [-0.16, 5.2]], det = 27.04 - 0.0256 = 27.0144
    # S^-1 = [[5.2, 0.16], [0.16, 5.2]] / 27.0144 ; K = P- S^-1
    p = np.array([[1.2, -0.16], [-0.16, 1.2]])
    s_inv = np.array([[5.2, 0.16], [0.16, 5.2]]) / 27.0144
    k = p @ s_inv
    expect = x_pred + k @ np.array([1.0, -2.0])
    np.testing.assert_allclose(out.xy, expect, atol=1e-12)
    # hand: K = [[1.2*5.2-0.16*0.16, 1.2*0.16-0.16*5.2], [.., ..]] / 27.0144
    assert k[0, 0] == pytest.approx((6.24 - 0.0256) / 27.0144, abs=1e-12)
    assert k[0, 1] == pytest.approx((0.192 - 0.832) / 27.0144, abs=1e-12)


def test_threshold_grows_with_steps_and_matches_vectorised():
    rng = np.random.default_rng(0)
    L = rng.uniform(0.5, 0.9, 40)
    hv = rng.uniform(0.0, 0.02, 40)
    g = GESThreshold(gamma=2.0, sigma_l_frac=0.15)
    seq = np.array([g.step(a, b) for a, b in zip(L, hv)])
    assert np.all(np.diff(seq) > 0)
    assert seq[0] > 2.0
    np.testing.assert_allclose(ges_thresholds(L, hv, gamma=2.0), seq, atol=1e-12)
    # hand value after two steps of 1 m, heading var 0: sqrt(2 * 0.15^2) + 2
    assert ges_thresholds([1.0, 1.0], [0.0, 0.0], gamma=2.0)[-1] == pytest.approx(math.sqrt(0.045) + 2.0)


def test_vectorised_thresholds_with_resets_match_stateful():
    rng = np.random.default_rng(1)
    L = rng.uniform(0.5, 0.9, 30)
    hv = rng.uniform(0.0, 0.02, 30)
    mask = np.zeros(30, bool)
    mask[[4, 5, 17]] = True
    rv = rng.uniform(0.5, 2.0, 30)
    for model in ("white", "bias"):
        g = GESThreshold(gamma=1.0, init_var=0.3, heading_error=model)
        seq = []
        for i in range(30):
            seq.append(g.step(L[i], hv[i]))
            if mask[i]:
                g.reset(rv[i])
        np.testing.assert_allclose(ges_thresholds(L, hv, 1.0, mask, rv, init_var=0.3, heading_error=model), seq,
                                   atol=1e-12, err_msg=model)


@pytest.mark.parametrize("model", ["white", "bias"])
def test_ges_accumulator_equals_trace_of_predicted_covariance(model):
    pdr = make_pdr(np.full(30, 0.7), np.linspace(0, 3, 30), 0.02)
    f = FusionFilter(cfg(gamma=1.0, heading_error=model), pdr.xy[0])
    accepted = 0
    for i in range(30):
        cands = [np.array([pdr.xy[i + 1] + 0.3])] if i % 7 == 3 else []
        c = None if model == "white" else f.ges.cross_std
        p_before = np.trace(f.covariance) + np.trace(step_process_noise(0.7, pdr.heading[i], 0.02, 0.1, c))
        out = f.step(0.7, pdr.heading[i], 0.02, cands)
        accepted += out.accepted
        assert out.threshold == pytest.approx(math.sqrt(p_before) + 1.0, abs=1e-9)
        assert f.ges.var == pytest.approx(np.trace(f.covariance), abs=1e-9)
    assert accepted == 4


def test_bias_model_hand_computed_and_grows_faster():
    # two steps of L = 1 m, sigma_psi = 0.1 rad, sigma_L = 0.1 m: c = 0.1 then 0.2
    # sigma_p^2 = 2 * 0.01 + 0.2^2 = 0.06 (bias) vs 2 * 0.01 + 2 * 0.01 = 0.04 (white)
    b = GESThreshold(gamma=0.0, sigma_l_frac=0.1, heading_error="bias")
    w = GESThreshold(gamma=0.0, sigma_l_frac=0.1, heading_error="white")
    assert b.step(1.0, 0.01) == pytest.approx(math.sqrt(0.02))
    assert b.step(1.0, 0.01) == pytest.approx(math.sqrt(0.06))
    w.step(1.0, 0.01)
    assert w.step(1.0, 0.01) == pytest.approx(math.sqrt(0.04))
    b.reset(0.5)
    assert b.cross_std == 0.0 and b.step(1.0, 0.01) == pytest.approx(math.sqrt(0.52))
    # the filter's cross-track process noise of the 2nd step is (0.1 + 0.1)^2 - 0.1^2 = 0.03
    f = FusionFilter(cfg(heading_error="bias", init_std=0.0), (0.0, 0.0))
    f.step(1.0, 0.0, 0.01)
    f.step(1.0, 0.0, 0.01)
    np.testing.assert_allclose(f.covariance, np.diag([0.02, 0.04]), atol=1e-12)
    rng = np.random.default_rng(3)
    L, hv = rng.uniform(0.5, 0.9, 50), rng.uniform(0.001, 0.02, 50)
    assert np.all(ges_thresholds(L, hv, 1.0, heading_error="bias")[1:] > ges_thresholds(L, hv, 1.0)[1:])


def test_ges_rejects_far_accepts_near():
    pdr = straight_walk(10, 0.7, 0.0, 0.01)
    truth = pdr.xy[6]  # position after step 5
    far = fuse(pdr, [(5, np.array([truth + [30.0, 0.0]]))], cfg())
    near = fuse(pdr, [(5, np.array([truth + [0.8, 0.4]]))], cfg())
    assert far.used_rank.tolist() == [RANK_NONE] and not far.accepted.any()
    np.testing.assert_allclose(far.xy, pdr.xy, atol=1e-9)  # no update: pure PDR
    assert near.used_rank.tolist() == [0] and near.accepted[5] and near.accepted.sum() == 1
    assert near.thresholds[5] > np.linalg.norm([0.8, 0.4])
    assert np.linalg.norm(near.xy[6] - (truth + [0.8, 0.4])) < 0.9  # pulled towards the candidate


def test_first_candidate_in_rank_order_not_closest():
    pdr = straight_walk(10)
    p = pdr.xy[4]
    c = np.array([p + [50, 0], p + [-40, 3], p + [0.0, 1.2], p + [0.1, 0.0], p + [0.0, 0.1]])
    res = fuse(pdr, [(3, c)], cfg(gamma=1.0))
    assert res.used_rank.tolist() == [2]  # rank 2 is the first within T, though rank 3/4 are closer
    f = FusionFilter(cfg(gamma=1.0), pdr.xy[0])
    for i in range(3):
        f.step(0.7, 0.0, 0.01)
    f.step(0.7, 0.0, 0.01, [c[2:3]])
    np.testing.assert_allclose(res.xy[4], f.position, atol=1e-12)


def test_no_candidate_closer_no_update_and_no_reset():
    pdr = straight_walk(12)
    c = np.array([pdr.xy[6] + [10.0, 10.0], pdr.xy[6] + [-9.0, 8.0]])
    res = fuse(pdr, [(5, c)], cfg())
    ref = fuse(pdr, [], cfg())
    np.testing.assert_array_equal(res.xy, ref.xy)
    np.testing.assert_array_equal(res.thresholds, ref.thresholds)
    assert res.used_rank.tolist() == [RANK_NONE]


def test_smoothing_formula():
    pdr = straight_walk(5, 1.0, 0.0, 0.0)
    z = np.array([[3.5, 1.0]])
    sharp = FusionFilter(cfg(smoothing=1.0), pdr.xy[0])
    soft = FusionFilter(cfg(smoothing=0.6), pdr.xy[0])
    for i in range(2):
        sharp.step(1.0, 0.0, 0.0)
        soft.step(1.0, 0.0, 0.0)
    prev = soft.position.copy()
    np.testing.assert_allclose(prev, [2.0, 0.0])
    x_post = sharp.step(1.0, 0.0, 0.0, [z]).xy
    out = soft.step(1.0, 0.0, 0.0, [z])
    np.testing.assert_allclose(out.xy, 0.6 * x_post + 0.4 * prev, atol=1e-12)
    np.testing.assert_allclose(out.cov, sharp.covariance, atol=1e-12)  # covariance is not smoothed
    # steps without an update are not smoothed (would shorten steps) ...
    np.testing.assert_allclose(soft.step(1.0, 0.0, 0.0).xy - out.xy, [1.0, 0.0], atol=1e-12)
    # ... unless asked to
    every = FusionFilter(cfg(smoothing=0.6, smooth_every_step=True), (0.0, 0.0))
    np.testing.assert_allclose(every.step(1.0, 0.0, 0.0).xy, [0.6, 0.0], atol=1e-12)


def test_ablation_modes_gross_outlier_at_rank1():
    # true walk east; the PDR heading is biased by 0.1 rad so visual fixes are useful.
    n = 40
    true = make_pdr(np.full(n, 0.7), np.zeros(n), 0.0)
    pdr = make_pdr(np.full(n, 0.7), np.full(n, 0.1), 0.004)
    obs = []
    for i in (9, 19, 29, 39):
        good = true.xy[i + 1] + [0.3, -0.2]
        c = np.vstack([good + [0.5, 0.5], good + [1.0, -1.0], good])
        if i == 29:  # gross outlier at rank 1
            c = np.vstack([true.xy[i + 1] + [0.0, 35.0], c])
        obs.append((i, c))
    res = {m: fuse(pdr, obs, cfg(mode=m, gamma=2.0, obs_std=1.0, smoothing=0.9)) for m in
           ("ges", "top1", "voted", "none")}
    err = {m: np.linalg.norm(r.xy - true.xy, axis=1) for m, r in res.items()}
    np.testing.assert_allclose(res["none"].xy, pdr.xy, atol=1e-9)
    assert not res["none"].accepted.any()
    assert res["top1"].accepted.sum() == 4 and res["voted"].accepted.sum() == 4
    assert res["ges"].used_rank.tolist() == [0, 0, 1, 0]  # outlier skipped, next candidate used
    assert err["top1"][30] > 5.0           # pulled off by the outlier (Kalman gain ~ 0.3 of 35 m)
    assert err["ges"][30] < 2.0            # not pulled off
    assert err["voted"][30] < 3.0          # the three consistent candidates outvote the outlier
    assert err["ges"][-1] < err["none"][-1]
    assert res["ges"].used_rank.dtype.kind == "i"


def test_top_k_limits_candidates():
    pdr = straight_walk(6)
    p = pdr.xy[3]
    c = np.vstack([np.tile(p + [80.0, 0.0], (25, 1)), p])
    assert fuse(pdr, [(2, c)], cfg()).used_rank.tolist() == [RANK_NONE]
    assert fuse(pdr, [(2, c)], cfg(top_k=26)).used_rank.tolist() == [25]


def test_time_keyed_observations_go_to_next_step():
    pdr = straight_walk(6, dt=0.5)  # steps at 0.5, 1.0, ..., 3.0 s
    c = np.array([[0.0, 0.0]])
    res = fuse(pdr, [(0.75, c), (1.0, c), Observation(c, t=9.0), Observation(c, step=4), (0.1, c)], cfg())
    assert res.obs_step.tolist() == [1, 1, -1, 4, 0]
    assert res.t.shape == (7,) and res.t[1] == 0.5
    assert res.xy.shape == (7, 2) and res.cov.shape == (7, 2, 2) and res.thresholds.shape == (6,)


def test_bad_inputs_raise():
    pdr = straight_walk(4)
    with pytest.raises(ValueError, match="mode"):
        FusionConfig(mode="kalman")
    with pytest.raises(ValueError, match="step index"):
        fuse(pdr, [(7, np.zeros((1, 2)))], cfg())
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        fuse(pdr, [(1, np.zeros((3, 3)))], cfg())
    with pytest.raises(ValueError, match="non-finite"):
        fuse(pdr, [(1, np.array([[np.nan, 0.0]]))], cfg())
    with pytest.raises(ValueError, match="bad step"):
        FusionFilter(cfg(), (0, 0)).step(-1.0, 0.0, 0.0)
