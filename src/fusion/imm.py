"""Two-track multiple-model fusion: an EKF on each PDR track, weighted by its fix likelihood.

Both PDR variants are available at fusion time (:func:`src.pdr.pipeline.run_pdr_pair`): the same
step times, two headings -- with and without magnetic disturbance rejection (the step lengths agree with
the default heading filter; with the Madgwick modes they differ by millimetres, the vertical acceleration
depending on the attitude). Each filter propagates with its own track's lengths and headings. Which one
drifts less differs from walk to walk (and within a walk), and the visual fixes tell: a track whose
prediction lands near the retrieved places is the one to believe. :class:`MultiModelFusionFilter`
runs one :class:`~src.fusion.ekf.ExtendedFusionFilter` per track (each with its own gate, clusters
and updates) and keeps the model probabilities ``mu_j`` of a multiple-model estimator (Bar-Shalom,
Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*, 11.6)::

    mu_j  <-  (1 - pi) mu_j + pi / M                      Markov switching before each informative list
    mu_j  <-  mu_j l_j / sum_i mu_i l_i                   Bayes with the list's likelihood
    l_j    =  eps u + (1 - eps) sum_c w_c / W N(z_c; x_j^-, P_j^- + R_c)

(``pi = imm_switch``, ``eps = imm_outlier``, ``u = 1 / imm_clutter_area``; ``z_c, R_c, w_c`` the
candidate clusters of :func:`src.fusion.gating.cluster_candidates`, ``W`` their total weight;
``x_j^-, P_j^-`` model ``j``'s predicted position and covariance at the beacon). The outlier floor
makes a list far from both predictions uninformative (ratio -> 1: such a list leaves ``mu`` exactly as it
is, so a wrong fix far outside both gates changes nothing); the switching term keeps either model
recoverable. The reported estimate is the most
probable model's (``imm_output=map``, the default; tied models: their mean) or the probability-weighted
mixture of the models' positions (``mean``; covariance: the mixture's, spread of the means included), in
the batch output and in :attr:`position` / :attr:`covariance` / :attr:`state` alike. The
filters do not share state (their heading offsets refer to different PDR headings), so this is the
multiple-model "bank" with IMM-style switching priors, not the full IMM state mixing. Causal.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from src.fusion.gating import cluster_candidates

__all__ = ["MultiModelFusionFilter", "list_log_likelihood"]


def list_log_likelihood(cands: np.ndarray, x: np.ndarray, P_pos: np.ndarray, cfg: Any,
                        obs_std: float | None = None) -> float | np.ndarray:
    """log ``l`` of a ranked (K, 2) candidate list given a predicted position ``x`` (2,) with covariance
    ``P_pos`` (2, 2): outlier floor plus the rank-weighted Gaussian mixture over the list's clusters
    (fix std ``obs_std``, default ``cfg.obs_std``). ``x`` (M, 2) and ``P_pos`` (M, 2, 2): M predictions
    at once, (M,) log-likelihoods."""
    cl = cluster_candidates(np.asarray(cands, dtype=np.float64)[: cfg.top_k], cfg.cluster_radius,
                            cfg.obs_std if obs_std is None else obs_std)
    x = np.asarray(x, dtype=np.float64)
    P = np.asarray(P_pos, dtype=np.float64)
    one = x.ndim == 1
    x, P = x.reshape(-1, 1, 2), P.reshape(-1, 1, 2, 2)
    S = P + cl.R[None]                                   # (M, C, 2, 2)
    nu = cl.z[None] - x                                  # (M, C, 2)
    a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * d - b * b
    d2 = (d * nu[..., 0] ** 2 - 2 * b * nu[..., 0] * nu[..., 1] + a * nu[..., 1] ** 2) / det
    pi = cl.weight / cl.weight.sum()
    mix = np.sum(pi * np.exp(-0.5 * d2) / (2 * math.pi * np.sqrt(det)), axis=1)
    eps = cfg.imm_outlier
    ll = np.log(eps / cfg.imm_clutter_area + (1.0 - eps) * mix)
    return float(ll[0]) if one else ll


class MultiModelFusionFilter:
    """A bank of extended filters, one per PDR track, mixed by their fix likelihoods (see module doc).

    Parameters
    ----------
    cfg : :class:`src.fusion.kalman.FusionConfig` (the EKF's parameters plus ``imm_switch``,
        ``imm_outlier``, ``imm_clutter_area``, ``imm_prior``).
    start_xy, start_cov : start position and covariance (as the EKF's).
    n_models : number of tracks (2: the fused base first, then the alternative).
    """

    def __init__(self, cfg: Any, start_xy: Sequence[float] | np.ndarray, start_cov: np.ndarray | None = None,
                 n_models: int = 2):
        from src.fusion.ekf import ExtendedFusionFilter

        self.cfg = cfg
        self.filters = [ExtendedFusionFilter(cfg, start_xy, start_cov) for _ in range(n_models)]
        prior = np.full(n_models, (1.0 - cfg.imm_prior) / max(n_models - 1, 1))
        prior[0] = cfg.imm_prior if n_models > 1 else 1.0
        self.mu = prior
        self.num_steps = 0

    def _output_weights(self) -> np.ndarray:
        """Weights of the models in the reported estimate: ``mu`` (``imm_output=mean``) or the most
        probable model alone (``map``; tied models share equally), as :meth:`run` reports."""
        if self.cfg.imm_output == "map":
            w = (self.mu == self.mu.max()).astype(np.float64)
            return w / w.sum()
        return self.mu

    @property
    def position(self) -> np.ndarray:
        """(2,) the reported position (the estimate of :meth:`run`'s ``xy`` after the last step)."""
        return np.einsum("j,jk->k", self._output_weights(), np.array([f.position for f in self.filters]))

    @property
    def covariance(self) -> np.ndarray:
        """(2, 2) the reported covariance (of the mixture ``imm_output=mean``; the MAP model's for ``map``)."""
        xs = np.array([f.position for f in self.filters])
        return _mixture_cov(self._output_weights()[None], xs[None],
                            np.array([f.covariance for f in self.filters])[None])[0]

    @property
    def state(self) -> np.ndarray:
        """(4,) the most probable model's ``[x, y, heading offset, scale]`` with the reported position."""
        s = self.filters[int(np.argmax(self.mu))].state
        s[:2] = self.position
        return s

    def step(self, length: float, heading: float, heading_var: float, candidate_lists: Any = (),
             alt: Sequence[tuple[float, ...]] = ()):
        """One step of every track (streaming): ``length, heading, heading_var`` of the first track, ``alt`` the
        ``(heading, heading_var)`` (that track's step length = ``length``) or ``(length, heading, heading_var)``
        of each further track. Returns a ``StepOutcome``."""
        from src.fusion.kalman import StepOutcome

        if len(alt) != len(self.filters) - 1 or any(len(a) not in (2, 3) for a in alt):
            raise ValueError(f"MultiModelFusionFilter.step: {len(self.filters)} tracks need {len(self.filters) - 1} "
                             f"alt ([length,] heading, heading_var) tuples, got {list(alt)!r}")
        lists = list(candidate_lists)
        steps = [(length, heading, heading_var)] + [tuple(a) if len(a) == 3 else (length, *a) for a in alt]
        tracks = [tuple(np.array([v], dtype=np.float64) for v in st) for st in steps]
        r = self.run(tracks, {0: lists} if lists else {})
        return StepOutcome(r["xy"][0].copy(), r["cov"][0].copy(), float(r["thresholds"][0]), bool(r["accepted"][0]),
                           r["ranks"].get(0, []))

    def run(self, tracks: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
            lists_by_step: dict[int, list[np.ndarray]]) -> dict[str, Any]:
        """Fuse ``m`` steps of every track (``tracks[j] = (length, heading, heading_var)``, the same number of
        steps; each filter predicts with its own track's lengths and headings).

        Returns the EKF's ``run`` layout (``xy``, ``cov``, ``state``, ``accepted``, ``thresholds``,
        ``ranks``) plus ``mu`` (m, M): the model probabilities after each step. At a beacon step accepted,
        ranks and the threshold (its predicted gate radius, before any update) are those of the model
        most probable after the step's lists; between beacons the threshold is the most probable model's.
        """
        from src.fusion.kalman import _check_candidates

        M = len(self.filters)
        if len(tracks) != M:
            raise ValueError(f"MultiModelFusionFilter: {M} filters, {len(tracks)} tracks")
        ins = [f._block_inputs(*tr) for f, tr in zip(self.filters, tracks)]
        m = len(ins[0][0])
        if any(len(i[0]) != m for i in ins):
            raise ValueError("MultiModelFusionFilter: the tracks have different numbers of steps")
        out = self.filters[0]._block_output(m)
        out["mu"] = np.empty((m, M))
        ends = sorted(k for k in lists_by_step if 0 <= k < m and len(lists_by_step[k]))
        if not ends or ends[-1] != m - 1:
            ends.append(m - 1)
        cfg = self.cfg
        i0 = 0
        for k in ends if m else []:
            sl = slice(i0, k + 1)
            preds = [f._predict(L[sl], psi[sl], hv[sl]) for f, (L, psi, hv) in zip(self.filters, ins)]
            pos = np.stack([p[0] for p in preds], axis=1)      # (n, M, 2)
            cov = np.stack([p[1] for p in preds], axis=1)      # (n, M, 2, 2)
            thr = np.stack([p[2] for p in preds], axis=1)      # (n, M)
            n = k + 1 - i0
            mu_seg = np.broadcast_to(self.mu, (n, M)).copy()
            lists = lists_by_step.get(k, [])
            best = int(np.argmax(self.mu))   # the reported model until the beacon's lists are in
            out["thresholds"][sl] = thr[:, best]
            out["state"][sl, 2:] = self.filters[best].ekf.x[2:, 0]
            if lists:
                where = f"MultiModelFusionFilter.step {self.num_steps + k}"
                lists = [_check_candidates(c, where) for c in lists]
                acc_ranks = []
                for c in lists:  # each list: switching prior, Bayes on the predictions, then each filter's update
                    stds = [f.obs_std for f in self.filters]
                    if all(v == stds[0] for v in stds):  # one clustering of the list for every model
                        ll = list_log_likelihood(c, np.array([f.ekf.x[:2, 0] for f in self.filters]),
                                                 np.array([f.ekf.P[:2, :2] for f in self.filters]), cfg, stds[0])
                    else:
                        ll = np.array([list_log_likelihood(c, f.position, f.covariance, cfg, f.obs_std)
                                       for f in self.filters])
                    if ll.max() - ll.min() > 1e-9:  # a list that tells the tracks apart (else mu is left as it is)
                        mu = (1.0 - cfg.imm_switch) * self.mu + cfg.imm_switch / M
                        w = mu * np.exp(ll - ll.max())
                        self.mu = w / w.sum()
                    acc_ranks.append([f._update([c], where) for f in self.filters])
                post = int(np.argmax(self.mu))
                out["thresholds"][k] = thr[-1, post]   # the beacon's radius: the model reported after its lists
                out["ranks"][k] = [r[post][1][0] for r in acc_ranks]
                out["accepted"][k] = any(r[post][0] for r in acc_ranks)
                pos[-1] = [f.position for f in self.filters]
                cov[-1] = [f.covariance for f in self.filters]
                mu_seg[-1] = self.mu
            out["mu"][sl] = mu_seg
            if cfg.imm_output == "map" and not np.any(mu_seg.max(axis=1) == mu_seg.min(axis=1)):
                j = np.argmax(mu_seg, axis=1)     # the most probable model's estimate alone
                r = np.arange(n)
                out["xy"][sl], out["cov"][sl] = pos[r, j], cov[r, j]
            else:  # the mixture (and "map" while the models are tied: their mean)
                if cfg.imm_output == "map":
                    mu_seg = (mu_seg == mu_seg.max(axis=1, keepdims=True)).astype(np.float64)
                    mu_seg /= mu_seg.sum(axis=1, keepdims=True)
                out["xy"][sl] = np.einsum("nj,njk->nk", mu_seg, pos)
                out["cov"][sl] = _mixture_cov(mu_seg, pos, cov)
            out["state"][sl, :2] = out["xy"][sl]
            if lists:
                out["state"][k, 2:] = self.filters[post].ekf.x[2:, 0]
            i0 = k + 1
        self.num_steps += m
        return out


def _mixture_cov(mu: np.ndarray, pos: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """(n, 2, 2) covariance of the Gaussian mixtures with weights ``mu`` (n, M), means ``pos`` (n, M, 2)
    and covariances ``cov`` (n, M, 2, 2)."""
    mean = np.einsum("nj,njk->nk", mu, pos)
    dev = pos - mean[:, None]
    return np.einsum("nj,njab->nab", mu, cov + dev[..., :, None] * dev[..., None, :])
