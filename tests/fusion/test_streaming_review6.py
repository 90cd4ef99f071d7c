"""StreamingLocalizer / particle filter review 6: returned arrays are the caller's, and outlier_prob=0 reports
the list it used."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from src.fusion.kalman import FusionConfig, paper_config, pf_config
from src.fusion.streaming import StreamingLocalizer
from src.pdr.online import Step


def _run(cfg, mutate):
    origin = np.array([500000.0, 4500000.0])
    loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=origin, start_t=0.0)
    for i in range(4):
        if i == 2:
            loc.push_candidates(0.5 * (i + 1) - 0.1, origin + np.array([[2.0, 0.3], [40.0, 9.0]]))
        out = loc.push_step(Step(0.5 * (i + 1), i, 0.7, 0.0, 0.01, 0.0, 0.0))
        if mutate:  # the app's own coordinates, converted in place
            out.xy -= origin
            out.cov *= 0.0
    return loc.result()


@pytest.mark.parametrize("cfg", [FusionConfig(), paper_config(), FusionConfig(filter="pf")], ids=["ekf", "kf", "pf"])
def test_mutating_a_returned_step_leaves_the_stored_track_alone(cfg):
    """Before: push_step returned the very xy/cov arrays that result() reads (result().xy became ~0)."""
    ref, got = _run(cfg, False), _run(cfg, True)
    assert ref.xy[1, 0] > 500000.0
    assert np.array_equal(got.xy, ref.xy) and np.array_equal(got.cov, ref.cov)


def test_pf_outlier_prob_zero_reports_the_list_that_moved_it():
    """outlier_prob=0 and particles far from every candidate: their likelihood underflows to 0 and
    P(not outlier) was 0/0 = NaN, so a list that pulled the estimate onto it was reported as not used."""
    cfg = pf_config(outlier_prob=0.0, particles=1000)
    loc = StreamingLocalizer(None, cfg, fs=100.0, start_xy=(0.0, 0.0), start_cov=np.eye(2) * 100.0 ** 2, start_t=0.0)
    truth = np.array([30.0, -20.0])
    loc.push_candidates(0.1, truth + np.random.default_rng(0).normal(0, 1.0, (25, 2)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 'invalid value encountered in divide'
        out = loc.push_step(Step(0.5, 0, 0.0, 0.0, 0.01, 0.0, 0.0))
    assert np.linalg.norm(out.xy - truth) < 10.0  # the weights were updated: the estimate is at the fix
    r = loc.result()
    assert out.accepted and r.accepted.tolist() == [True]
    assert out.ranks == [0] and r.used_rank.tolist() == [0] and r.obs_step.tolist() == [0]
