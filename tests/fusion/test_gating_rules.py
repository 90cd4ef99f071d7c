"""The EKF's acceptance rules with either gate, and small batch-fusion contracts.

``select``, ``min_support``, ``confirm_above_m`` and ``max_gate_m`` apply with ``gate="chi2"`` and
``gate="paper"`` alike; the paper gate tests the clusters of the whole list (the list's own ranks and
rank weights); several lists on one step meet the state (and radius) the previous one left; the RTS
smoother survives a parameter without noise; ``fuse`` dates ``xy[0]`` at ``pdr.start_t``; the
two-track bank reports the threshold of the model it reports.
"""
from __future__ import annotations

import numpy as np
import pytest

from src.fusion.ekf import ExtendedFusionFilter
from src.fusion.imm import MultiModelFusionFilter
from src.fusion.kalman import FusionConfig, default_config, fuse
from src.utils.errors import DataError

from ._synth import make_pdr, straight_walk


def _far(pred, n=10):
    return [pred + [200.0 + 30 * i, 0.0] for i in range(n)]


@pytest.mark.parametrize("confirm", [0.0, None])
def test_select_rank_takes_the_best_ranked_gated_cluster_with_or_without_confirmation(confirm):
    pdr = straight_walk(n=10, length=0.7)
    pred = pdr.xy[10]
    c = np.array([pred + [0.0, 4.0], pred] + _far(pred))  # rank 0 4 m off (inside the gate), rank 1 on the prediction
    used = {sel: fuse(pdr, [(9, c)], FusionConfig(filter="ekf", select=sel, confirm_above_m=confirm,
                                                  cluster_radius=2.0)).used_rank.tolist()
            for sel in ("likelihood", "rank")}
    assert used == {"likelihood": [1], "rank": [0]}


def test_select_rank_among_confirmed_clusters():
    """Two beacons whose two clusters both agree with the PDR displacement (both confirmed): "rank" takes
    the best-ranked confirmed one, "likelihood" the one on the prediction."""
    pdr = straight_walk(n=20, length=0.7)
    lists = [(k, np.array([pdr.xy[k + 1] + [0.0, 3.0], pdr.xy[k + 1]] + _far(pdr.xy[k + 1]))) for k in (9, 19)]
    for sel, want in (("rank", 0), ("likelihood", 1)):
        r = fuse(pdr, lists, FusionConfig(filter="ekf", select=sel, confirm_above_m=0.0, cluster_radius=2.0,
                                          heading_max=None, scale_max=None))
        assert r.used_rank[1] == want
        if sel == "rank":
            assert r.state[-1, 2] != 0.0   # confirmed (3 m off the prediction): the heading offset is updated too


def test_paper_gate_applies_min_support_confirmation_and_the_metre_bound():
    pdr = straight_walk(n=10, length=0.7)
    pred = pdr.xy[10]
    lone = np.array([pred + [300.0, 0.0]] * 24 + [pred + [0.0, 1.0]])   # rank 24 alone near the prediction
    for gate in ("chi2", "paper"):
        r = fuse(pdr, [(9, lone)], FusionConfig(filter="ekf", gate=gate, min_support=0.5, confirm_above_m=None))
        assert r.used_rank.tolist() == [-1], gate
        # the first fix has nothing to confirm it: position only, the heading offset is held
        r = fuse(pdr, [(9, (pred + [0.0, 1.0])[None])], FusionConfig(filter="ekf", gate=gate, confirm_above_m=0.0,
                                                                   cluster_radius=0.0))
        assert r.accepted[9] and r.state[-1, 2] == 0.0, gate
    off = (pred + [0.0, 10.0])[None]    # inside the paper radius (gamma 30 m), outside a 5 m bound
    base = dict(filter="ekf", gate="paper", gamma=30.0, confirm_above_m=None)
    assert fuse(pdr, [(9, off)], FusionConfig(**base, max_gate_m=None)).used_rank.tolist() == [0]
    assert fuse(pdr, [(9, off)], FusionConfig(**base, max_gate_m=5.0, gate_growth=0.0)).used_rank.tolist() == [-1]


def test_paper_gate_keeps_the_lists_rank_weights():
    """Rank 0 outside the radius; rank 1 alone 2 m north, ranks 2 + 3 together 2 m south: weighted by their
    ranks in the list (0.5 vs 1/3 + 1/4), not renumbered inside the gated subset (1 vs 1/2 + 1/3)."""
    pdr = straight_walk(n=10, length=0.7)
    pred = pdr.xy[10]
    c = np.array([pred + [100.0, 0.0], pred + [0.0, 2.0], pred + [0.0, -2.0], pred + [0.0, -2.0]])
    r = fuse(pdr, [(9, c)], FusionConfig(filter="ekf", gate="paper", cluster_radius=1.0, confirm_above_m=None))
    assert r.used_rank.tolist() == [2] and r.xy[-1, 1] < 0
    r = fuse(pdr, [(9, c)], FusionConfig(filter="ekf", gate="paper", cluster_radius=1.0, confirm_above_m=None,
                                         select="rank"))
    assert r.used_rank.tolist() == [1]   # the paper's rule: the best-ranked cluster in the radius


def test_second_list_on_a_step_is_gated_against_the_state_the_first_left():
    pdr = straight_walk(n=60, length=0.7, heading_var=0.01)
    cfg = FusionConfig(filter="ekf", gate="paper", confirm_above_m=None, max_gate_m=None, cluster_radius=0.0)
    first = pdr.xy[60][None]
    f = ExtendedFusionFilter(cfg, pdr.xy[0])
    before = f.run(pdr.length, pdr.heading, pdr.heading_var, {59: [first]})["thresholds"][59]
    after = np.sqrt(np.trace(f.covariance)) + cfg.gamma
    assert after < before - 1.0
    second = (f.position + [0.0, 0.5 * (before + after)])[None]   # inside the old radius, outside the new one
    obs = [(59, first), (59, second)]
    assert fuse(pdr, obs, cfg).used_rank.tolist() == [0, -1]
    assert fuse(pdr, obs, FusionConfig(filter="kf", gate="paper")).used_rank.tolist() == [0, -1]  # as the paper's KF


@pytest.mark.parametrize("over", [dict(scale_std0=0.0, scale_rw=0.0), dict(heading_std0=0.0, heading_rw=0.0)])
def test_rts_smoother_with_a_noiseless_parameter(over):
    pdr = straight_walk(n=10, length=0.7)
    r = fuse(pdr, [(5, np.array([[3.6, 0.5]]))], FusionConfig(filter="ekf", smoother="rts", **over))
    assert np.all(np.isfinite(r.xy)) and np.all(np.isfinite(r.cov))
    col = 3 if "scale_rw" in over else 2
    np.testing.assert_allclose(r.state[:, col], r.state[0, col], atol=1e-12)   # no noise: the parameter stays put


def test_fuse_dates_the_start_at_pdr_start_t():
    pdr = straight_walk(n=6, length=0.7)          # steps at 0.5 .. 3.0 s
    pdr.t_samples = np.linspace(0.0, 3.0, 301)    # the IMU starts earlier than the walk
    pdr.start_t = 0.2
    assert fuse(pdr, [], FusionConfig(mode="none")).t[0] == 0.2
    assert fuse(pdr, [], FusionConfig(mode="none"), start_t=0.1).t[0] == 0.1
    del pdr.start_t
    assert fuse(pdr, [], FusionConfig(mode="none")).t[0] == 0.0
    del pdr.t_samples
    assert fuse(pdr, [], FusionConfig(mode="none")).t[0] == 0.5


def test_non_finite_step_time_is_an_error():
    pdr = straight_walk(n=6, length=0.7)
    pdr.step_t = pdr.step_t.copy()
    pdr.step_t[2] = np.nan
    with pytest.raises(DataError, match="step time 2 is nan"):
        fuse(pdr, [(1.2, np.array([[1.4, 0.5]]))], FusionConfig())


def test_imm_reports_the_threshold_of_the_model_most_probable_after_the_list():
    n = 40
    L = np.full(n, 0.7)
    a = make_pdr(L, np.zeros(n), 0.01)
    b = make_pdr(L, np.full(n, 0.3), 0.002)      # other heading, smaller yaw variance: a smaller radius
    tracks = [(t.length, t.heading, t.heading_var) for t in (a, b)]
    cfg = default_config()
    r = MultiModelFusionFilter(cfg, (0.0, 0.0)).run(tracks, {39: [b.xy[40][None]]})   # a fix on track 1
    assert np.argmax(r["mu"][38]) == 0 and np.argmax(r["mu"][39]) == 1
    thr = [ExtendedFusionFilter(cfg, (0.0, 0.0))._predict(*t)[2] for t in tracks]
    assert thr[0][-1] != thr[1][-1]
    assert r["thresholds"][39] == thr[1][-1]
    np.testing.assert_array_equal(r["thresholds"][:39], thr[0][:39])   # before the beacon: model 0's
