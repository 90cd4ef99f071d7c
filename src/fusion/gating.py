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
    """Groups of agreeing candidates (arrays over the ``C`` clusters, in order of their best rank)."""

    z: np.ndarray          #: (C, 2) rank-weighted mean positions
    R: np.ndarray          #: (C, 2, 2) measurement noise
    weight: np.ndarray     #: (C,) sum of the members' rank weights
    best_rank: np.ndarray  #: (C,) 0-based rank of each cluster's best-ranked member
    size: np.ndarray       #: (C,) number of members

    def __len__(self) -> int:
        return len(self.weight)

    def __getitem__(self, i: int) -> "Cluster":
        sl = slice(i, i + 1)
        return Cluster(self.z[sl], self.R[sl], self.weight[sl], self.best_rank[sl], self.size[sl])


def rank_weights(k: int) -> np.ndarray:
    """(k,) rank weights ``1 / (r + 1)`` for 0-based ranks."""
    return 1.0 / np.arange(1, k + 1, dtype=np.float64)


@lru_cache(maxsize=64)
def chi2_gate(prob: float, dof: int = 2) -> float:
    """Chi-square quantile: squared Mahalanobis distances below it pass the gate."""
    from scipy.stats import chi2

    return float(chi2.ppf(prob, dof))


_CACHE: dict[tuple, Cluster] = {}
_CACHE_SIZE = 16


def cluster_candidates(cands: np.ndarray, radius: float, obs_std: float) -> Cluster:
    """Group a ranked (K, 2) candidate list (best first) into clusters (see the module docstring).

    ``radius <= 0`` gives one cluster per candidate (``R = obs_std^2 I``), i.e. rank order only.
    The last few lists' clusters are memoised (the two-track bank scores and gates one list four
    times); callers get fresh copies.
    """
    c = np.ascontiguousarray(cands, dtype=np.float64)
    key = (c.shape, c.tobytes(), float(radius), float(obs_std))
    hit = _CACHE.get(key)
    if hit is None:
        hit = _cluster(c, radius, obs_std)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = hit
    return Cluster(hit.z.copy(), hit.R.copy(), hit.weight.copy(), hit.best_rank.copy(), hit.size.copy())


def _cluster(c: np.ndarray, radius: float, obs_std: float) -> Cluster:
    k = len(c)
    w = rank_weights(k)
    base = obs_std ** 2
    if radius <= 0 or k == 1:
        return Cluster(c.copy(), np.broadcast_to(np.eye(2) * base, (k, 2, 2)).copy(), w, np.arange(k),
                       np.ones(k, dtype=np.int64))
    near = ((((c[:, None, :] - c[None, :, :]) ** 2).sum(-1)) <= radius * radius).tolist()
    label = [0] * k
    seeds: list[int] = []
    for r in range(k):
        row = near[r]
        for j, sd in enumerate(seeds):
            if row[sd]:
                label[r] = j
                break
        else:
            label[r] = len(seeds)
            seeds.append(r)
    n = len(seeds)
    lab = np.asarray(label)
    sw = np.bincount(lab, w, n)
    z = np.stack([np.bincount(lab, w * c[:, 0], n), np.bincount(lab, w * c[:, 1], n)], axis=1) / sw[:, None]
    size = np.bincount(lab, minlength=n)
    R = np.broadcast_to(np.eye(2) * base, (n, 2, 2)).copy()
    if np.any(size > 1):  # weighted spread of each cluster / n_eff, all clusters at once
        dev = c - z[lab]
        f = sw ** 3 / np.bincount(lab, w * w, n)       # sum w * n_eff  (n_eff = (sum w)^2 / sum w^2)
        f[size < 2] = np.inf                            # a single image: obs_std^2 I exactly
        sxx = np.bincount(lab, w * dev[:, 0] * dev[:, 0], n)
        sxy = np.bincount(lab, w * dev[:, 0] * dev[:, 1], n)
        syy = np.bincount(lab, w * dev[:, 1] * dev[:, 1], n)
        R[:, 0, 0] += sxx / f
        R[:, 0, 1] += sxy / f
        R[:, 1, 0] += sxy / f
        R[:, 1, 1] += syy / f
    return Cluster(z, R, sw, np.asarray(seeds), size)


def select_cluster(clusters: Cluster, pred: np.ndarray, P_pos: np.ndarray, gate: float | None
                   ) -> tuple[int | None, float]:
    """Index of the best cluster under the innovation gate and its squared Mahalanobis distance.

    ``gate``: chi-square threshold on ``d^2 = nu^T (P_pos + R)^-1 nu``; None: no gate. The best
    accepted cluster maximises ``log w - d^2 / 2 - log det(S) / 2`` (rank weight x Gaussian
    likelihood of the innovation). None when no cluster passes.
    """
    S = P_pos[None] + clusters.R
    nu = clusters.z - np.asarray(pred, dtype=np.float64)[None]
    a, b, d = S[:, 0, 0], S[:, 0, 1], S[:, 1, 1]
    det = a * d - b * b
    d2 = (d * nu[:, 0] ** 2 - 2 * b * nu[:, 0] * nu[:, 1] + a * nu[:, 1] ** 2) / det
    score = np.log(clusters.weight) - 0.5 * d2 - 0.5 * np.log(det)
    if gate is not None:
        score = np.where(d2 < gate, score, -np.inf)
    j = int(np.argmax(score))
    if not np.isfinite(score[j]):
        return None, math.inf
    return j, float(d2[j])
