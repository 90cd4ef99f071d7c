"""Candidate clusters and innovation gating for the extended filters (EKF and particle filter).

A top-25 list from place recognition is not 25 independent guesses: a place that several
candidates agree on (several reference images of it retrieved) is stronger evidence than
rank 1 alone. :func:`cluster_candidates` groups the ranked list greedily in rank order (a
candidate joins the first cluster whose best-ranked member lies within ``radius``; otherwise it
opens a new cluster) and summarises each cluster by

* its **rank weight** ``w = sum_r 1 / (r + 1)`` over the members' 0-based ranks ``r``;
* its **position** ``z``: the rank-weighted mean of the members;
* its **measurement noise** ``R = obs_std^2 I + C / n_eff``: the fix noise of one right
  reference image plus the uncertainty of the weighted mean from the members' spread ``C``
  (weighted covariance; ``n_eff = (sum w)^2 / sum w^2``).

:func:`chi2_gate` is the innovation test: a cluster is accepted only if the squared
Mahalanobis distance ``nu^T S^-1 nu`` of its innovation ``nu = z - H x^-`` against
``S = H P^- H^T + R`` is below the chi-square quantile of ``gate_prob`` with 2 degrees of
freedom. Among the accepted clusters the filter takes the one with the largest
``w N(nu; 0, S)`` (evidence from the list times agreement with the prediction).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["Cluster", "cluster_candidates", "chi2_gate", "rank_weights", "select_cluster"]


@dataclass
class Cluster:
    """One group of agreeing candidates."""

    z: np.ndarray        #: (2,) rank-weighted mean position
    R: np.ndarray        #: (2, 2) measurement noise
    weight: float        #: sum of the members' rank weights
    best_rank: int       #: 0-based rank of the best-ranked member
    size: int            #: number of members


def rank_weights(k: int) -> np.ndarray:
    """(k,) rank weights ``1 / (r + 1)`` for 0-based ranks."""
    return 1.0 / np.arange(1, k + 1, dtype=np.float64)


@lru_cache(maxsize=64)
def chi2_gate(prob: float, dof: int = 2) -> float:
    """Chi-square quantile: squared Mahalanobis distances below it pass the gate."""
    from scipy.stats import chi2

    return float(chi2.ppf(prob, dof))


def cluster_candidates(cands: np.ndarray, radius: float, obs_std: float) -> list[Cluster]:
    """Group a ranked (K, 2) candidate list (best first) into clusters (see the module docstring).

    ``radius <= 0`` gives one cluster per candidate (``R = obs_std^2 I``), i.e. rank order only.
    """
    c = np.asarray(cands, dtype=np.float64)
    k = len(c)
    w = rank_weights(k)
    base = obs_std ** 2
    if radius <= 0 or k == 1:
        eye = np.eye(2) * base
        return [Cluster(c[r].copy(), eye.copy(), float(w[r]), r, 1) for r in range(k)]
    d2 = ((c[:, None, :] - c[None, :, :]) ** 2).sum(-1)
    label = np.full(k, -1, dtype=np.int64)
    seeds: list[int] = []
    for r in range(k):
        for j, s in enumerate(seeds):
            if d2[r, s] <= radius * radius:
                label[r] = j
                break
        else:
            label[r] = len(seeds)
            seeds.append(r)
    out = []
    for j, s in enumerate(seeds):
        idx = np.flatnonzero(label == j)
        ww = w[idx]
        sw = float(ww.sum())
        z = (ww[:, None] * c[idx]).sum(0) / sw
        R = np.eye(2) * base
        if len(idx) > 1:
            dev = c[idx] - z
            cov = (ww[:, None, None] * dev[:, :, None] * dev[:, None, :]).sum(0) / sw
            n_eff = sw * sw / float((ww * ww).sum())
            R = R + cov / n_eff
        out.append(Cluster(z, R, sw, int(s), len(idx)))
    return out


def select_cluster(clusters: list[Cluster], pred: np.ndarray, P_pos: np.ndarray, gate: float | None
                   ) -> tuple[Cluster | None, float]:
    """Best cluster under the innovation gate (``gate``: chi-square threshold on d^2; None: no gate).

    Returns the cluster (or None) and its squared Mahalanobis distance.
    """
    best, best_score, best_d2 = None, -math.inf, math.inf
    for cl in clusters:
        S = P_pos + cl.R
        nu = cl.z - pred
        a, b, d = S[0, 0], S[0, 1], S[1, 1]
        det = a * d - b * b
        d2 = (d * nu[0] * nu[0] - 2 * b * nu[0] * nu[1] + a * nu[1] * nu[1]) / det
        if gate is not None and not d2 < gate:
            continue
        score = math.log(cl.weight) - 0.5 * d2 - 0.5 * math.log(det)
        if score > best_score:
            best, best_score, best_d2 = cl, score, d2
    return best, best_d2
