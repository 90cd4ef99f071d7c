"""Particle filter over (x, y, heading offset, step-length scale) (``fusion.filter=pf``).

A multi-hypothesis alternative to the extended Kalman filter of :mod:`src.fusion.ekf`, with the
same state and the same per-step model (heading offset and scale random walks per metre walked,
white along/cross-track step noise from the PDR's own variances), but no single gated candidate:
the measurement likelihood of a particle at position ``p`` given a ranked top-k list
``c_0 .. c_{k-1}`` is a mixture over all candidates plus an outlier component::

    l(p) = eps u + (1 - eps) sum_r pi_r N(c_r; p, obs_std^2 I),    pi_r ∝ 1 / (r + 1)

(``eps = outlier_prob``, ``u`` = uniform density over the list's bounding box grown by 10 m, at
least 1 / 100 m^-2). So several candidates that agree on a place add up, a wrong rank 1 far from
every particle only costs the outlier floor, and a place off the current cloud is kept as a
low-weight hypothesis until later lists confirm it. Resampling: filterpy's
``monte_carlo.systematic_resample`` when the effective sample size falls below ``N / 2``. The
estimate is the weighted mean (and covariance) of the particles.

Reproducibility: all randomness comes from ``cfg.seed`` (filterpy's resampler draws from NumPy's
global generator, so its state is swapped in and out around each call and the global generator is
left untouched).
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np
from filterpy.monte_carlo import systematic_resample

from src.fusion.gating import rank_weights

__all__ = ["ParticleFusionFilter"]


class ParticleFusionFilter:
    """Step-by-step particle filter; same interface as :class:`src.fusion.kalman.FusionFilter`.

    Parameters
    ----------
    cfg : :class:`src.fusion.kalman.FusionConfig` (``filter="pf"``; uses ``particles``,
        ``outlier_prob``, ``seed``, ``obs_std``, ``init_std``, ``heading_std0``, ``heading_rw``,
        ``scale_std0``, ``scale_rw``, ``sigma_l_frac``, ``top_k``).
    start_xy : (2,) start position (m).
    start_cov : (2, 2) start position covariance; default ``cfg.init_std^2 I``.
    """

    def __init__(self, cfg: Any, start_xy: Sequence[float] | np.ndarray, start_cov: np.ndarray | None = None):
        self.cfg = cfg
        start = np.asarray(start_xy, dtype=np.float64).reshape(-1)
        if start.shape != (2,) or not np.all(np.isfinite(start)):
            raise ValueError(f"ParticleFusionFilter: start_xy must be two finite numbers, got {start_xy!r}")
        n = cfg.particles
        self.rng = np.random.default_rng(cfg.seed)
        self._np_state = np.random.RandomState(cfg.seed).get_state()
        cov = (np.eye(2) * cfg.init_std ** 2 if start_cov is None
               else np.asarray(start_cov, dtype=np.float64).reshape(2, 2))
        X = np.empty((4, n))
        X[:2] = start[:, None] + np.linalg.cholesky(cov + 1e-12 * np.eye(2)) @ self.rng.standard_normal((2, n))
        X[2] = self.rng.standard_normal(n)  # scaled by the start heading std at the first step
        X[3] = 1.0 + cfg.scale_std0 * self.rng.standard_normal(n)
        self.X = X
        self.w = np.full(n, 1.0 / n)
        self._prev_hv: float | None = None
        self._rw = rank_weights(cfg.top_k)
        self.num_steps = 0
        self.resamples = 0

    # -- state ---------------------------------------------------------------------------
    @property
    def state(self) -> np.ndarray:
        """(4,) weighted mean ``[x, y, heading offset, scale]``."""
        return self.X @ self.w

    @property
    def position(self) -> np.ndarray:
        return self.X[:2] @ self.w

    @property
    def covariance(self) -> np.ndarray:
        d = self.X[:2] - self.position[:, None]
        return (d * self.w) @ d.T

    @property
    def effective_size(self) -> float:
        return 1.0 / float(np.sum(self.w ** 2))

    # -- one step ------------------------------------------------------------------------
    def _likelihood(self, cands: np.ndarray) -> tuple[np.ndarray, int, float]:
        """Per-particle mixture likelihood, the most responsible rank and P(not outlier)."""
        cfg = self.cfg
        c = cands[: cfg.top_k]
        pi = self._rw[: len(c)] / self._rw[: len(c)].sum()
        var = cfg.obs_std ** 2
        d2 = (self.X[0][:, None] - c[:, 0]) ** 2 + (self.X[1][:, None] - c[:, 1]) ** 2   # (N, K)
        comp = np.exp(-0.5 * d2 / var) * (pi / (2.0 * math.pi * var))                  # (N, K)
        lo, hi = c.min(0) - 10.0, c.max(0) + 10.0
        u = 1.0 / max(float(np.prod(hi - lo)), 100.0)
        inl = comp.sum(1)
        lik = cfg.outlier_prob * u + (1.0 - cfg.outlier_prob) * inl
        p_in = float(self.w @ ((1.0 - cfg.outlier_prob) * inl / lik))
        rank = int(np.argmax(self.w @ comp))
        return lik, rank, p_in

    def step(self, length: float, heading: float, heading_var: float,
             candidate_lists: Iterable[np.ndarray] = ()):
        """Fuse one PDR step and the candidate lists observed on it (returns a ``StepOutcome``)."""
        from src.fusion.kalman import RANK_NONE, StepOutcome, _check_candidates

        where = f"ParticleFusionFilter.step {self.num_steps}"
        if not (math.isfinite(length) and math.isfinite(heading) and math.isfinite(heading_var)) \
                or length < 0 or heading_var < 0:
            raise ValueError(f"{where}: bad step (length={length!r}, heading={heading!r}, "
                             f"heading_var={heading_var!r})")
        cfg, X, rng = self.cfg, self.X, self.rng
        n = X.shape[1]
        if self._prev_hv is None:
            X[2] *= cfg.heading_std0 if cfg.heading_std0 is not None else math.sqrt(heading_var)
            self._prev_hv = heading_var
        e = rng.standard_normal((4, n))
        q_d = cfg.heading_rw ** 2 * length + max(0.0, heading_var - self._prev_hv)
        self._prev_hv = heading_var
        X[2] += math.sqrt(q_d) * e[0]
        X[3] += cfg.scale_rw * math.sqrt(length) * e[1]
        sl = X[3] * length
        along = sl * (1.0 + cfg.sigma_l_frac * e[2])
        cross = sl * math.sqrt(heading_var) * e[3]
        psi = heading + X[2]
        c, s = np.cos(psi), np.sin(psi)
        X[0] += along * c - cross * s
        X[1] += along * s + cross * c
        accepted = False
        ranks: list[int] = []
        for cands in candidate_lists:
            cands = _check_candidates(cands, where)
            if cfg.mode == "none":
                ranks.append(RANK_NONE)
                continue
            lik, rank, p_in = self._likelihood(cands)
            w = self.w * lik
            tot = float(w.sum())
            if not (tot > 0 and math.isfinite(tot)):
                ranks.append(RANK_NONE)
                continue
            self.w = w / tot
            ok = p_in > 0.5
            ranks.append(rank if ok else RANK_NONE)
            accepted = accepted or ok
            if self.effective_size < 0.5 * n:
                self._resample()
        self.num_steps += 1
        return StepOutcome(self.position, self.covariance, float("nan"), accepted, ranks)

    def _resample(self) -> None:
        outer = np.random.get_state()
        np.random.set_state(self._np_state)
        try:
            idx = systematic_resample(self.w)
        finally:
            self._np_state = np.random.get_state()
            np.random.set_state(outer)
        self.X = self.X[:, idx].copy()
        self.w = np.full(len(self.w), 1.0 / len(self.w))
        self.resamples += 1
