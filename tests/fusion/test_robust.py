"""Robust acceptance of the default EKF (conf/fusion/default.yaml) against consistent wrong retrievals.

Real wrong top-25 lists cluster on confusable places: several candidates agree on one wrong place, so
the cluster looks like strong evidence. Repeated at beacon after beacon, such clusters must not drag
the default filter further than its metre bound on the gate (``max_gate_m + gate_growth x distance
since the last fix``), and must not turn its heading offset / step scale beyond their bounds.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from src.fusion.kalman import FusionConfig, fuse

from ._synth import make_pdr

ROOT = Path(__file__).resolve().parents[2]
L, EVERY, N = 0.7, 40, 800      # 0.7 m steps, a beacon every 40 steps (28 m), 560 m in all


def _default_cfg() -> FusionConfig:
    d = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/fusion/default.yaml"), resolve=True)
    d.pop("_target_")
    return FusionConfig(**d)


def _walk():
    """A walk with two turns; the PDR is exact (any offset of the fused track comes from the fixes)."""
    head = np.concatenate([np.zeros(300), np.full(250, math.pi / 2), np.full(N - 550, math.pi / 4)])
    return make_pdr(np.full(N, L), head, math.radians(5.0) ** 2)


def _wrong_lists(pdr, dist, seed=0):
    """At every beacon: ranks 0-5 agree on one wrong place ``dist`` m from the truth in a random
    direction (a confusable place), ranks 6-24 scattered 80-300 m away."""
    rng = np.random.default_rng(seed)
    obs = []
    for i in range(EVERY - 1, N, EVERY):
        truth = pdr.xy[i + 1]
        a = rng.uniform(0, 2 * math.pi)
        lo, hi = dist
        place = truth + rng.uniform(lo, hi) * np.array([math.cos(a), math.sin(a)])
        c = np.vstack([place + rng.normal(0, 1.0, (6, 2)),
                       truth + rng.uniform(80, 300, (19, 1)) * np.c_[np.cos(b := rng.uniform(0, 6.3, 19)), np.sin(b)]])
        obs.append((i, c))
    return obs


def _fuse(pdr, obs, cfg):
    """The default is the two-track bank (filter=imm): here both tracks are the same PDR, so it is exactly
    the one-track EKF under the default parameters (tests/fusion/test_imm.py)."""
    return fuse(pdr, obs, cfg, alt=pdr)


def _max_error(pdr, obs, cfg):
    res = _fuse(pdr, obs, cfg)
    return float(np.linalg.norm(res.xy - pdr.xy, axis=1).max()), res


def test_far_consistent_wrong_clusters_are_rejected_by_the_metre_bound():
    cfg = _default_cfg()
    pdr = _walk()
    obs = _wrong_lists(pdr, (45.0, 80.0))
    bound = cfg.max_gate_m + cfg.gate_growth * N * L   # the widest the bound gets: no fix accepted all walk
    assert bound < 45.0
    err, res = _max_error(pdr, obs, cfg)
    assert err < 1e-6 and not res.accepted.any()
    # without the bound (the chi-square gate alone, as before) the same lists are accepted and drag the track
    loose = dataclasses.replace(cfg, max_gate_m=None, min_support=0.0, confirm_above_m=None, heading_max=None,
                                scale_max=None)
    err_loose, res_loose = _max_error(pdr, obs, loose)
    assert res_loose.accepted.any() and err_loose > bound


def test_near_wrong_clusters_cannot_drag_beyond_the_gate_bound_or_turn_the_filter():
    """Wrong places 8-13 m off pass the gate; they are rarely confirmed (random directions), so they
    move the position only and the track stays near the gate bound instead of drifting away."""
    cfg = _default_cfg()
    pdr = _walk()
    bound = cfg.max_gate_m + cfg.gate_growth * EVERY * L
    loose = dataclasses.replace(cfg, max_gate_m=None, min_support=0.0, confirm_above_m=None, heading_max=None,
                                scale_max=None)
    errs, errs_loose = [], []
    for seed in range(8):
        obs = _wrong_lists(pdr, (8.0, 13.0), seed=seed)
        err, res = _max_error(pdr, obs, cfg)
        assert res.accepted.any()                                   # they do pass the gate
        assert np.abs(res.state[:, 2]).max() <= cfg.heading_max + 1e-9
        assert np.abs(res.state[:, 3] - 1.0).max() <= cfg.scale_max + 1e-9
        errs.append(err)
        errs_loose.append(_max_error(pdr, obs, loose)[0])
    assert np.median(errs) <= bound                                 # typically within the gate bound
    assert max(errs) < 2 * bound                                    # an occasional chance confirmation
    # better than no robustness on (nearly) every seed and on average: with min_support 0 (F3) an occasional
    # chance confirmation of a wrong place can turn the filter once (seed 7: 25.4 m against 19.2 m loose)
    assert sum(e < el for e, el in zip(errs, errs_loose)) >= 7
    assert np.mean(errs) < 0.6 * np.mean(errs_loose)
    # (F4's fix std 2.5 m: the loose filter drags a median 28.7 m, 1.75 x the bound; 2 x with 1.5 m)
    assert np.median(errs_loose) > 1.5 * bound


def test_right_fixes_are_confirmed_and_correct_heading():
    """Right fixes at consecutive beacons agree with the PDR displacement: the whole state is updated."""
    cfg = _default_cfg()
    truth = _walk()
    pdr = make_pdr(truth.length, truth.heading - 0.1, truth.heading_var)   # PDR heading 0.1 rad off
    rng = np.random.default_rng(0)
    obs = [(i, np.vstack([truth.xy[i + 1] + rng.normal(0, 1.0, (4, 2)),
                          truth.xy[i + 1] + rng.uniform(80, 300, (21, 1))]))
           for i in range(EVERY - 1, N, EVERY)]
    res = _fuse(pdr, obs, cfg)
    assert res.accepted.sum() >= len(obs) - 1
    assert 0.05 < res.state[-1, 2] < 0.15          # confirmed fixes turn the heading offset towards 0.1 rad
    assert np.linalg.norm(res.xy[-1] - truth.xy[-1]) < 3.0


def test_a_lone_right_candidate_at_a_low_rank_is_used():
    """Real top-25 lists often hold the right place once, at rank 5-20, with the higher ranks spread over
    the city (MSGC on the simulated walk: R@1 ~27 %). Inside the gate such a candidate is the evidence
    the paper's GES uses; the default filter (min_support 0) takes it too, and its position pulls the
    track back after a PDR offset (a support share of 35 % of the rank weight rejected it)."""
    cfg = _default_cfg()
    truth = _walk()
    pdr = make_pdr(truth.length, truth.heading - 0.05, truth.heading_var)   # PDR heading 0.05 rad off
    rng = np.random.default_rng(1)
    obs = []
    for i in range(EVERY - 1, N, EVERY):
        far = truth.xy[i + 1] + rng.uniform(80, 300, (25, 1)) * np.c_[np.cos(b := rng.uniform(0, 6.3, 25)), np.sin(b)]
        far[10] = truth.xy[i + 1] + rng.normal(0, 1.0, 2)     # the right place, once, at rank 11
        obs.append((i, far))
    res = _fuse(pdr, obs, cfg)
    assert (res.used_rank == 10).sum() >= len(obs) - 2 and set(res.used_rank.tolist()) <= {10, -1}
    err = np.linalg.norm(res.xy - truth.xy, axis=1)
    err_pdr = np.linalg.norm(pdr.xy - truth.xy, axis=1)
    assert err[-1] < 3.0 < err_pdr[-1]
    strict = dataclasses.replace(cfg, min_support=0.35, confirm_support=0.2)   # the previous default's shares
    assert not _fuse(pdr, obs, strict).accepted.any()
