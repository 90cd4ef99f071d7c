"""Two-track multiple-model fusion (filter=imm): model probabilities from the fixes, streaming = batch,
bad input; the innovation-adapted fix noise (obs_adapt)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from src.fusion.imm import list_log_likelihood
from src.fusion.kalman import FusionConfig, fuse
from src.fusion.streaming import StreamingLocalizer
from src.pdr.online import Step

from ._synth import make_pdr


def _two_tracks(n=300, seed=0, drift=0.004):
    """The truth, a track with the true headings ("good") and one whose heading drifts ``drift`` rad per
    step ("bad", as a gyro-only heading in a disturbed building); same steps."""
    rng = np.random.default_rng(seed)
    head = np.repeat(rng.uniform(-math.pi, math.pi, n // 40 + 1), 40)[:n]
    L = rng.uniform(0.6, 0.8, n)
    truth = make_pdr(L, head, 0.0)
    good = make_pdr(L, head + rng.normal(0, 0.01, n), 0.003)
    bad = make_pdr(L, head + drift * np.arange(n), 0.003)
    return truth, good, bad


def _fixes(truth, every=25, first=10, noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    return [(i, truth.xy[i + 1][None] + rng.normal(0, noise, (1, 2)) if noise else truth.xy[i + 1][None].copy())
            for i in range(first, len(truth.length), every)]


def _mu(res_cfg, base, alt, fixes):
    from src.fusion.imm import MultiModelFusionFilter

    f = MultiModelFusionFilter(res_cfg, base.xy[0])
    r = f.run([(base.length, base.heading, base.heading_var), (alt.length, alt.heading, alt.heading_var)],
              {i: [c] for i, c in fixes})
    return r["mu"]


@pytest.mark.parametrize("order", ["good_first", "bad_first"])
def test_fixes_pick_the_track_that_drifts_less(order):
    truth, good, bad = _two_tracks()
    base, alt = (good, bad) if order == "good_first" else (bad, good)
    cfg = FusionConfig(filter="imm", imm_output="map")
    fixes = _fixes(truth, noise=0.5)
    mu = _mu(cfg, base, alt, fixes)
    good_idx = 0 if order == "good_first" else 1
    assert mu[-1, good_idx] > 0.9                     # the fixes tell which track to believe
    res = fuse(base, fixes, cfg, alt=alt)
    one = fuse(bad, fixes, FusionConfig(filter="ekf"))  # the single EKF on the drifting track
    err = np.percentile(np.linalg.norm(res.xy - truth.xy, axis=1)[100:], 75)
    err_one = np.percentile(np.linalg.norm(one.xy - truth.xy, axis=1)[100:], 75)
    assert err < 0.7 * err_one


def test_identical_tracks_equal_the_single_ekf():
    truth, good, _ = _two_tracks(n=150)
    fixes = _fixes(truth, noise=0.5)
    for out in ("mean", "map"):
        res = fuse(good, fixes, FusionConfig(filter="imm", imm_output=out), alt=good)
        one = fuse(good, fixes, FusionConfig(filter="ekf"))
        for f in ("xy", "cov", "accepted", "used_rank"):
            np.testing.assert_allclose(getattr(res, f), getattr(one, f), rtol=0, atol=1e-9, err_msg=f"{out} {f}")
    mu = _mu(FusionConfig(filter="imm"), good, good, fixes)
    np.testing.assert_allclose(mu, 0.5)


def test_a_list_far_from_both_tracks_barely_moves_the_model_probabilities():
    cfg = FusionConfig(filter="imm")
    P = np.eye(2) * 4.0
    far = np.array([[300.0, -250.0], [310.0, -240.0]])
    l_a = list_log_likelihood(far, np.array([0.0, 0.0]), P, cfg)
    l_b = list_log_likelihood(far, np.array([6.0, 0.0]), P, cfg)
    assert abs(l_a - l_b) < 1e-6                      # the outlier floor: no evidence either way
    near = np.array([[0.5, 0.0]])
    assert list_log_likelihood(near, np.array([0.0, 0.0]), P, cfg) > list_log_likelihood(near, np.array([6.0, 0.0]),
                                                                                            P, cfg) + 1.0


def test_imm_needs_the_other_track_with_the_same_steps():
    truth, good, bad = _two_tracks(n=60)
    with pytest.raises(ValueError, match="alt"):
        fuse(good, _fixes(truth), FusionConfig(filter="imm"))
    short = make_pdr(bad.length[:-1], bad.heading[:-1], 0.003)
    with pytest.raises(ValueError, match="same steps"):
        fuse(good, _fixes(truth), FusionConfig(filter="imm"), alt=short)
    with pytest.raises(ValueError, match="imm_output"):
        FusionConfig(filter="imm", imm_output="median")


@pytest.mark.parametrize("output", ["map", "mean"])
def test_imm_streaming_equals_batch(output):
    truth, good, bad = _two_tracks(n=120, seed=2)
    rng = np.random.default_rng(3)
    obs = []
    for i in range(5, 120, 11):
        c = truth.xy[i + 1] + rng.normal(0, 1.0, (25, 2))
        c[: rng.integers(0, 3)] += rng.uniform(-40, 40, 2)
        obs.append((float(good.step_t[i]), c))
    cfg = FusionConfig(filter="imm", imm_output=output)
    batch = fuse(good, obs, cfg, alt=bad, start_t=0.0)
    loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=good.xy[0], start_t=0.0)
    k = 0
    tied = True
    for i in range(len(good.length)):
        mk = lambda p: Step(float(p.step_t[i]), i, float(p.length[i]), float(p.heading[i]), float(p.heading_var[i]),
                            *p.xy[i + 1])
        s = mk(good)
        while k < len(obs) and obs[k][0] <= s.t:
            loc.push_candidates(*obs[k])
            k += 1
        out = loc.push_step(s, mk(bad))
        # what a caller reads between steps is what the step reported (the MAP model's estimate for map)
        np.testing.assert_allclose(loc.position(), out.xy, rtol=0, atol=1e-12)
        np.testing.assert_allclose(loc.covariance(), out.cov, rtol=0, atol=1e-12)
        tied = tied and bool(np.ptp(loc._filter.mu) < 1e-12)
    assert not tied                                    # the models did separate, so map and mean differ
    stream = loc.result()
    for f in ("accepted", "used_rank", "obs_step", "t"):
        np.testing.assert_array_equal(getattr(stream, f), getattr(batch, f), err_msg=f)
    for f in ("xy", "cov", "thresholds", "state"):
        np.testing.assert_allclose(getattr(stream, f), getattr(batch, f), rtol=1e-9, atol=1e-9, err_msg=f)
    assert batch.accepted.sum() > 0
    with pytest.raises(ValueError, match="alt_step"):
        StreamingLocalizer(None, cfg, fs=100.0, start_xy=good.xy[0]).push_step(mk(good))


def test_fix_noise_adapts_to_the_innovations():
    from src.fusion.ekf import ExtendedFusionFilter

    truth, good, _ = _two_tracks(n=400, seed=4)
    cfg = FusionConfig(obs_std=1.0, obs_adapt=0.2, gate_prob=0.99999, max_gate_m=40.0)
    for noise, lo, hi in ((0.0, 1.0, 1.0 + 1e-9), (5.0, 2.5, 10.0)):
        f = ExtendedFusionFilter(cfg, good.xy[0])
        f.run(good.length, good.heading, good.heading_var, {i: [c] for i, c in _fixes(truth, every=10, noise=noise)})
        assert lo <= f.obs_std <= hi, (noise, f.obs_std)
    f = ExtendedFusionFilter(FusionConfig(obs_std=1.0), good.xy[0])  # obs_adapt=0: fixed
    f.run(good.length, good.heading, good.heading_var, {i: [c] for i, c in _fixes(truth, every=10, noise=5.0)})
    assert f.obs_std == 1.0


def test_a_wrong_fix_far_outside_both_gates_changes_nothing():
    truth, good, bad = _two_tracks(n=200, seed=5)
    cfg = FusionConfig(filter="imm")
    fixes = _fixes(truth, every=30, noise=0.5)
    base = fuse(good, fixes, cfg, alt=bad)
    wrong = sorted(fixes + [(115, truth.xy[116][None] + [[300.0, -250.0]])], key=lambda f: f[0])
    res = fuse(good, wrong, cfg, alt=bad)
    assert not res.accepted[115] and res.used_rank[4] == -1
    for f in ("xy", "cov", "state"):
        np.testing.assert_allclose(getattr(res, f), getattr(base, f), rtol=0, atol=1e-12, err_msg=f)


def test_imm_streaming_equals_batch_when_the_tracks_lengths_differ():
    """The Madgwick heading modes give the two tracks step lengths millimetres apart; each filter
    propagates with its own track's lengths, streaming (push_step with the alt step) as batch (before,
    streaming ran the alt filter on the base track's lengths)."""
    truth, good, _ = _two_tracks(n=120, seed=2)
    bad = make_pdr(good.length * 1.03, good.heading + 0.004 * np.arange(120), 0.003)
    rng = np.random.default_rng(3)
    obs = [(float(good.step_t[i]), truth.xy[i + 1] + rng.normal(0, 1.0, (25, 2))) for i in range(5, 120, 11)]
    cfg = FusionConfig(filter="imm", imm_output="mean")
    batch = fuse(good, obs, cfg, alt=bad, start_t=0.0)
    loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=good.xy[0], start_t=0.0)
    k = 0
    for i in range(len(good.length)):
        mk = lambda p: Step(float(p.step_t[i]), i, float(p.length[i]), float(p.heading[i]), float(p.heading_var[i]),
                            *p.xy[i + 1])
        while k < len(obs) and obs[k][0] <= good.step_t[i]:
            loc.push_candidates(*obs[k])
            k += 1
        loc.push_step(mk(good), mk(bad))
    np.testing.assert_allclose(loc.result().xy, batch.xy, rtol=0, atol=1e-9)
