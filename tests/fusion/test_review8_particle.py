"""Particle filter review 8: 'accepted' / the used rank follow the posterior P(not outlier | list),
(1 - eps) sum_i w_i inl_i / sum_i w_i lik_i, not the prior-weighted mean of each particle's own
P(not outlier | particle) (which called a list that decisively moved a wide cloud 'not used')."""
from __future__ import annotations

import math

import numpy as np

from src.fusion.kalman import RANK_NONE, pf_config
from src.fusion.particle import ParticleFusionFilter


def _two_particles(x_far: float) -> ParticleFusionFilter:
    """Two equally weighted particles, one at the origin and one ``x_far`` m east."""
    f = ParticleFusionFilter(pf_config(particles=2, seed=0), [0.0, 0.0])
    f.X = np.array([[0.0, x_far], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    f.w = np.array([0.5, 0.5])
    f._prev_hv = 0.003
    return f


def _fix(f: ParticleFusionFilter, cands: np.ndarray) -> dict:
    return f.run(np.array([0.0]), np.array([0.0]), np.array([0.0]), {0: [cands]})


def test_a_list_that_moves_the_cloud_onto_it_is_reported_as_used():
    """One particle on the fix, one 40 m away: the update puts 99.6 % of the weight on the near one and
    P(inlier | list) = 0.99, yet the prior-weighted mean of the per-particle values was 0.498 ('not used')."""
    f = _two_particles(40.0)
    out = _fix(f, np.array([[0.5, 0.0]]))
    assert f.w[0] > 0.99  # the list did update the filter
    assert bool(out["accepted"][0]) and out["ranks"][0] == [0]


def test_p_in_is_the_posterior_inlier_probability():
    """Against a direct computation of the mixture posterior, on a cloud and a mixed list."""
    cfg = pf_config(particles=500, seed=3)
    f = ParticleFusionFilter(cfg, [0.0, 0.0], start_cov=np.eye(2) * 15.0 ** 2)
    rng = np.random.default_rng(1)
    f.w = rng.dirichlet(np.ones(500))
    cands = np.vstack([[3.0, -2.0], [2.0, -1.0], rng.uniform(-60.0, 60.0, (10, 2))])
    lik, rank, p_in = f._likelihood(cands)
    c = cands[: cfg.top_k]
    pi = 1.0 / (np.arange(len(c)) + 1.0)
    pi /= pi.sum()
    var = cfg.obs_std ** 2
    inl = np.zeros(500)
    for r in range(len(c)):
        d2 = ((f.X[:2].T - c[r]) ** 2).sum(1)
        inl += pi[r] * np.exp(-0.5 * d2 / var) / (2.0 * math.pi * var)
    area = max(float(np.prod(c.max(0) - c.min(0) + 20.0)), 100.0)
    eps = cfg.outlier_prob
    assert np.allclose(lik, eps / area + (1 - eps) * inl, rtol=1e-12, atol=0)
    assert math.isclose(p_in, (1 - eps) * float(f.w @ inl) / float(f.w @ lik), rel_tol=1e-12)


def test_a_list_far_from_every_particle_is_still_an_outlier():
    """The posterior is still small for a list nowhere near the cloud: not accepted, rank -1."""
    f = _two_particles(1.0)
    out = _fix(f, np.array([[200.0, 150.0], [210.0, 140.0]]))
    assert not bool(out["accepted"][0]) and out["ranks"][0] == [RANK_NONE]
