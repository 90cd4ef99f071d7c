"""Extended filters (EKF over position + heading offset + scale, particle filter), gating, RTS."""
from __future__ import annotations

import math

import numpy as np
import pytest

from src.fusion.ekf import ExtendedFusionFilter
from src.fusion.gating import chi2_gate, cluster_candidates, select_cluster
from src.fusion.kalman import RANK_NONE, FusionConfig, fuse
from src.fusion.streaming import StreamingLocalizer
from src.pdr.online import Step

from ._synth import make_pdr, noisy_walk_with_lists

OFFSET, SCALE = 0.15, 1.1   # the PDR heading is 0.15 rad too small, its steps 1.1x too short


def _biased_walk(n=240, seed=0, hv=0.004):
    """A true walk with turns and the PDR that sees it with a heading offset and a length scale."""
    rng = np.random.default_rng(seed)
    head = np.repeat(rng.uniform(-math.pi, math.pi, n // 30 + 1), 30)[:n] + rng.normal(0, 0.02, n)
    L = rng.uniform(0.6, 0.8, n)
    truth = make_pdr(L, head, 0.0)
    pdr = make_pdr(L / SCALE, head - OFFSET, hv)
    return truth, pdr


def _exact_fixes(truth, every=12, first=5):
    return [(i, truth.xy[i + 1][None].copy()) for i in range(first, len(truth.length), every)]


def test_ekf_recovers_heading_offset_and_scale_from_exact_fixes():
    truth, pdr = _biased_walk()
    cfg = FusionConfig(heading_std0=0.3, scale_std0=0.2, heading_rw=0.0, scale_rw=0.0, obs_std=0.05)
    res = fuse(pdr, _exact_fixes(truth), cfg)
    assert res.accepted.sum() == len(_exact_fixes(truth))           # every exact fix passes the gate
    assert res.state[-1, 2] == pytest.approx(OFFSET, abs=0.01)
    assert res.state[-1, 3] == pytest.approx(SCALE, abs=0.01)
    # with the state corrected, the track between the fixes follows the truth, the paper's KF does not
    err = np.linalg.norm(res.xy - truth.xy, axis=1)[120:]
    kf = fuse(pdr, _exact_fixes(truth), FusionConfig(filter="kf", gate="paper", obs_std=0.05, gamma=2.5))
    err_kf = np.linalg.norm(kf.xy - truth.xy, axis=1)[120:]
    assert err.max() < 0.3 and np.percentile(err_kf, 75) > 3 * np.percentile(err, 75)


def test_particle_filter_recovers_heading_offset_and_scale():
    truth, pdr = _biased_walk()
    cfg = FusionConfig(filter="pf", heading_std0=0.3, scale_std0=0.2, heading_rw=0.005, scale_rw=0.002,
                       obs_std=0.3, particles=2000, seed=1)
    res = fuse(pdr, _exact_fixes(truth), cfg)
    assert res.state[-1, 2] == pytest.approx(OFFSET, abs=0.04)
    assert res.state[-1, 3] == pytest.approx(SCALE, abs=0.04)
    assert np.percentile(np.linalg.norm(res.xy - truth.xy, axis=1)[120:], 75) < 1.0


@pytest.mark.parametrize("filt", ["ekf", "pf"])
def test_wrong_fix_far_outside_the_gate_changes_nothing(filt):
    truth, pdr = _biased_walk(n=120)
    fixes = _exact_fixes(truth, every=20)
    cfg = FusionConfig(filter=filt, obs_std=0.5, particles=300)
    base = fuse(pdr, fixes, cfg)
    wrong = fixes + [(70, truth.xy[71][None] + [[300.0, -250.0]])]
    res = fuse(pdr, wrong, cfg)
    assert res.used_rank[-1] == RANK_NONE and not res.accepted[70]
    for f in ("xy", "cov", "state"):
        np.testing.assert_allclose(getattr(res, f), getattr(base, f), rtol=0, atol=1e-12, err_msg=f)


def _case(seed=0, n=90):
    return noisy_walk_with_lists(seed, n)


@pytest.mark.parametrize("over", [{"filter": "ekf"}, {"filter": "ekf", "gate": "paper", "smoothing": 0.8},
                                  {"filter": "ekf", "mode": "top1"}, {"filter": "pf", "particles": 200}])
def test_streaming_equals_batch(over):
    pdr, obs = _case()
    cfg = FusionConfig(**over)
    batch = fuse(pdr, obs, cfg, start_t=10.0)
    loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=pdr.xy[0], start_t=10.0)
    k = 0
    for i in range(len(pdr.length)):
        s = Step(float(pdr.step_t[i]), i, float(pdr.length[i]), float(pdr.heading[i]), float(pdr.heading_var[i]),
                 *pdr.xy[i + 1])
        while k < len(obs) and obs[k][0] <= s.t:
            loc.push_candidates(*obs[k])
            k += 1
        loc.push_step(s)
    for o in obs[k:]:
        loc.push_candidates(*o)
    stream = loc.result()
    for f in ("accepted", "used_rank", "obs_step", "t"):
        np.testing.assert_array_equal(getattr(stream, f), getattr(batch, f), err_msg=f)
    for f in ("xy", "cov", "state", "thresholds"):   # closed-form segments vs one step at a time
        np.testing.assert_allclose(getattr(stream, f), getattr(batch, f), rtol=1e-9, atol=1e-9, err_msg=f)
    assert 0 < batch.accepted.sum()


def test_rts_smoothing_is_offline_and_better_than_causal():
    truth, pdr = _biased_walk(seed=3)
    rng = np.random.default_rng(0)
    fixes = [(i, truth.xy[i + 1][None] + rng.normal(0, 1.0, (1, 2))) for i in range(5, len(truth.length), 15)]
    causal = fuse(pdr, fixes, FusionConfig())
    smooth = fuse(pdr, fixes, FusionConfig(smoother="rts"))
    assert causal.filtered_xy is None
    np.testing.assert_allclose(smooth.filtered_xy, causal.xy, atol=1e-12)      # same causal run underneath
    np.testing.assert_allclose(smooth.xy[-1], causal.xy[-1], atol=1e-9)        # nothing after the last step
    e_c = np.linalg.norm(causal.xy - truth.xy, axis=1)
    e_s = np.linalg.norm(smooth.xy - truth.xy, axis=1)
    assert np.mean(e_s) < 0.8 * np.mean(e_c)
    assert np.all(np.trace(smooth.cov, axis1=1, axis2=2) <= np.trace(causal.cov, axis1=1, axis2=2) + 1e-9)
    with pytest.raises(ValueError, match="rts"):
        FusionConfig(filter="pf", smoother="rts")


def test_step_model_hand_computed():
    # one 1 m step east, scale 1, offset 0: F = [[1,0,0,1],[0,1,1,0],...]; P0 = diag(a, a, h, s)
    cfg = FusionConfig(init_std=0.5, heading_std0=0.1, scale_std0=0.2, heading_rw=0.05, scale_rw=0.01,
                       sigma_l_frac=0.15)
    f = ExtendedFusionFilter(cfg, (0.0, 0.0))
    f.step(1.0, 0.0, 0.01)
    np.testing.assert_allclose(f.state, [1.0, 0.0, 0.0, 1.0], atol=1e-15)
    P = f.ekf.P
    assert P[0, 0] == pytest.approx(0.25 + 0.2 ** 2 + 0.15 ** 2)          # + scale var * L^2 + along noise
    assert P[1, 1] == pytest.approx(0.25 + 0.1 ** 2 + 0.01)               # + offset var * L^2 + sigma_psi^2 L^2
    assert P[1, 2] == pytest.approx(0.1 ** 2) and P[0, 3] == pytest.approx(0.2 ** 2)
    assert P[2, 2] == pytest.approx(0.1 ** 2 + 0.05 ** 2) and P[3, 3] == pytest.approx(0.2 ** 2 + 0.01 ** 2)


def test_clusters_and_chi2_gate():
    assert chi2_gate(0.99) == pytest.approx(9.2103, abs=1e-4)
    c = np.array([[0.0, 0.0], [30.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [31.0, 0.0], [100.0, 100.0]])
    cl = cluster_candidates(c, radius=5.0, obs_std=1.0)
    assert cl.best_rank.tolist() == [0, 1, 5] and cl.size.tolist() == [3, 2, 1]
    w = 1.0 / np.arange(1, 7)
    assert cl.weight[0] == pytest.approx(w[0] + w[2] + w[3])
    z0 = (w[0] * c[0] + w[2] * c[2] + w[3] * c[3]) / (w[0] + w[2] + w[3])
    np.testing.assert_allclose(cl.z[0], z0)
    np.testing.assert_allclose(cl.R[2], np.eye(2))                        # a single image: obs_std^2 I
    assert cl.R[0][0, 0] > 1.0 and cl.R[0][1, 1] == pytest.approx(1.0)    # spread along x only
    # prediction at the second place: the first cluster fails the gate, the second passes
    j, d2 = select_cluster(cl, np.array([30.0, 1.0]), np.eye(2), chi2_gate(0.99))
    assert j == 1 and d2 < chi2_gate(0.99)
    assert select_cluster(cl, np.array([60.0, 60.0]), np.eye(2), chi2_gate(0.99))[0] is None
    assert len(cluster_candidates(c, radius=0.0, obs_std=1.0)) == len(c)


def test_particle_filter_is_reproducible_and_leaves_global_rng_alone():
    pdr, obs = _case(seed=2)
    cfg = FusionConfig(filter="pf", particles=300, seed=7)
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    a = fuse(pdr, obs, cfg, start_t=10.0)
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    b = fuse(pdr, obs, cfg, start_t=10.0)
    np.testing.assert_array_equal(a.xy, b.xy)
    c = fuse(pdr, obs, FusionConfig(filter="pf", particles=300, seed=8), start_t=10.0)
    assert not np.array_equal(a.xy, c.xy)


def test_bad_extended_config_values():
    for kw, key in ((dict(filter="ukf"), "filter"), (dict(gate="radius"), "gate"), (dict(gate_prob=1.0), "gate_prob"),
                    (dict(particles=0), "particles"), (dict(heading_rw=-1.0), "heading_rw"),
                    (dict(smooth_every_step=True), "smooth_every_step")):
        with pytest.raises(ValueError, match=key):
            FusionConfig(**kw)
    with pytest.raises(ValueError, match="bad step"):
        ExtendedFusionFilter(FusionConfig(), (0, 0)).step(-1.0, 0.0, 0.0)


def test_second_fix_is_confirmed_against_the_pdr_displacement_after_a_large_first_correction():
    """Two-fix consistency compares the fixes' offset with the displacement the filter predicts since
    the held fix, not that plus the correction the held fix made: a start 8 m off must not keep the
    second (exact) fix from being confirmed and from correcting the heading offset."""
    n = 30
    truth = make_pdr(np.full(n, 0.7), np.zeros(n), 0.0)
    pdr = make_pdr(np.full(n, 0.7), np.full(n, -0.1), 1e-4)           # heading 0.1 rad too small
    fixes = [(9, np.repeat(truth.xy[10][None], 3, 0)), (19, np.repeat(truth.xy[20][None], 3, 0))]
    cfg = FusionConfig(filter="ekf", confirm_above_m=0.0, confirm_tol_m=5.0, cluster_radius=8.0)
    res = fuse(pdr, fixes, cfg, start_xy=truth.xy[0] + [0.0, 8.0], start_cov=np.eye(2) * 100.0)
    assert res.accepted.sum() == 2
    assert abs(res.state[15, 2]) < 1e-12         # the first fix is unconfirmed: position only
    assert res.state[-1, 2] > 0.005              # the second is confirmed: the heading offset moves towards +0.1


def test_bad_fusion_inputs_fail_loudly_and_leave_the_streaming_state_alone():
    pdr, obs = noisy_walk_with_lists(seed=1, n=40)
    for bad in (np.full((2, 2), np.nan), [[1.0, 2.0], [0.0, 1.0]], [[-1.0, 0.0], [0.0, 1.0]]):
        with pytest.raises(ValueError, match="start_cov"):
            fuse(pdr, obs, FusionConfig(), start_cov=bad)
    with pytest.raises(ValueError, match="observation 0 has time nan"):
        fuse(pdr, [(float("nan"), obs[0][1])], FusionConfig())
    with pytest.raises(ValueError, match="smoothing"):
        FusionConfig(filter="imm", smoothing=0.8)
    loc = StreamingLocalizer(None, FusionConfig(), fs=100.0, start_xy=pdr.xy[0], start_t=10.0)
    s = Step(float(pdr.step_t[0]), 0, float(pdr.length[0]), float(pdr.heading[0]), float(pdr.heading_var[0]),
             *pdr.xy[1])
    c = obs[0][1].copy()
    c[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        loc.push_candidates(float(pdr.step_t[0]) - 0.1, c)
    loc.push_step(s)                         # the bad list was never queued: the step fuses normally
    assert loc.num_steps == 1 and len(loc.result().xy) == 2


@pytest.mark.parametrize("mode", ["top1", "voted"])
def test_innovation_adapted_fix_noise_is_used_by_the_top1_and_voted_modes(mode):
    truth, pdr = _biased_walk(n=120, seed=3)
    rng = np.random.default_rng(0)
    fixes = [(i, truth.xy[i + 1][None] + rng.normal(0, 6.0, (1, 2))) for i in range(5, 120, 8)]
    fixed = fuse(pdr, fixes, FusionConfig(mode=mode, obs_std=0.5))
    adapted = fuse(pdr, fixes, FusionConfig(mode=mode, obs_std=0.5, obs_adapt=0.5))
    assert np.abs(adapted.xy - fixed.xy).max() > 0.1
    # the adapted (larger) fix variance follows the noisy fixes less closely: smaller jumps at the fixes
    jump = lambda r: np.mean([np.linalg.norm(r.xy[i + 1] - r.xy[i]) for i, _ in fixes])
    assert jump(adapted) < jump(fixed)
