"""Particle filter over (x, y, heading offset, step-length scale) (``fusion.filter=pf``).

A multi-hypothesis alternative to the extended Kalman filter of :mod:`src.fusion.ekf`, with the
same state and the same per-step model (heading offset and scale random walks per metre walked,
white along/cross-track step noise from the PDR's own variances), but no single gated candidate:
the measurement likelihood of a particle at position ``p`` given a ranked top-k list
``c_0 .. c_{k-1}`` is a mixture over all candidates plus an outlier component::

    l(p) = eps u + (1 - eps) sum_r pi_r N(c_r; p, obs_std^2 I),    pi_r ∝ 1 / (r + 1)

(``eps = outlier_prob``, ``u`` = uniform density over the list's bounding box grown by 10 m on
every side, ``1 / max(area, 100 m^2)``: at most 1 / 400 m^-2, the grown box being at least 20 m x
20 m). So several candidates that agree on a place add up, a wrong rank 1 far from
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

from src.fusion.block import BlockRunFilter
from src.fusion.gating import rank_weights

__all__ = ["ParticleFusionFilter"]


class ParticleFusionFilter(BlockRunFilter):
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
        """Per-particle mixture likelihood, the most responsible rank and P(not outlier | list)."""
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
        # P(not outlier | list): the posterior (1 - eps) sum w inl / sum w lik under the prior weights, as
        # ``rank`` is chosen (averaging each particle's own P(not outlier | particle) instead reported a list
        # that decisively moved a wide cloud as not used). Where every lik underflowed to 0 the list does
        # not update the weights (``_observe`` skips it), so the value is then unused
        tot = float(self.w @ lik)
        p_in = (1.0 - cfg.outlier_prob) * float(self.w @ inl) / tot if tot > 0 else 0.0
        rank = int(np.argmax(self.w @ comp))
        return lik, rank, p_in

    def _propagate(self, L: np.ndarray, psi: np.ndarray, hv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Move the particles over ``m`` steps without observations (vectorised over the steps).

        The noise is drawn as one (m, 4, N) block, the same numbers as ``m`` draws of (4, N).
        Returns the weighted mean states (m, 4) and position covariances (m, 2, 2) after each step.
        """
        cfg, X, w = self.cfg, self.X, self.w
        m, n = len(L), X.shape[1]
        if self._prev_hv is None:
            X[2] *= cfg.heading_std0 if cfg.heading_std0 is not None else math.sqrt(hv[0])
            self._prev_hv = float(hv[0])
        e = self.rng.standard_normal((m, 4, n))
        hv_prev = np.empty(m)
        hv_prev[0], hv_prev[1:] = self._prev_hv, hv[:-1]
        q_d = cfg.heading_rw ** 2 * L + np.maximum(0.0, hv - hv_prev)
        self._prev_hv = float(hv[-1])
        delta = X[2] + np.cumsum(np.sqrt(q_d)[:, None] * e[:, 0], axis=0)            # (m, N)
        scale = X[3] + np.cumsum((cfg.scale_rw * np.sqrt(L))[:, None] * e[:, 1], axis=0)
        sl = scale * L[:, None]
        along = sl * (1.0 + cfg.sigma_l_frac * e[:, 2])
        cross = sl * np.sqrt(hv)[:, None] * e[:, 3]
        ang = psi[:, None] + delta
        c, sn = np.cos(ang), np.sin(ang)
        px = X[0] + np.cumsum(along * c - cross * sn, axis=0)
        py = X[1] + np.cumsum(along * sn + cross * c, axis=0)
        X[0], X[1], X[2], X[3] = px[-1], py[-1], delta[-1], scale[-1]
        mx, my = px @ w, py @ w
        dx, dy = px - mx[:, None], py - my[:, None]
        cov = np.empty((m, 2, 2))
        cov[:, 0, 0], cov[:, 1, 1] = (dx * dx) @ w, (dy * dy) @ w
        cov[:, 0, 1] = cov[:, 1, 0] = (dx * dy) @ w
        return np.stack([mx, my, delta @ w, scale @ w], axis=1), cov

    def _observe(self, lists: Iterable[np.ndarray], where: str) -> tuple[bool, list[int]]:
        from src.fusion.kalman import RANK_NONE, _check_candidates

        n = self.X.shape[1]
        accepted, ranks = False, []
        for cands in lists:
            cands = _check_candidates(cands, where)
            if self.cfg.mode == "none":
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
        return accepted, ranks

    def run(self, length: np.ndarray, heading: np.ndarray, heading_var: np.ndarray,
            lists_by_step: dict[int, list[np.ndarray]], chunk: int = 8) -> dict[str, Any]:
        """Fuse ``m`` steps; same layout as :meth:`src.fusion.ekf.ExtendedFusionFilter.run`.

        Segments between observations are propagated as blocks of at most ``chunk`` steps.
        """
        L, psi, hv = self._block_inputs(length, heading, heading_var)
        m = len(L)
        out = self._block_output(m)
        ends = sorted(k for k in lists_by_step if 0 <= k < m and len(lists_by_step[k]))
        if m and (not ends or ends[-1] != m - 1):
            ends.append(m - 1)
        i0 = 0
        for k in ends:
            for a in range(i0, k + 1, chunk):
                b = min(a + chunk, k + 1)
                out["state"][a:b], out["cov"][a:b] = self._propagate(L[a:b], psi[a:b], hv[a:b])
                out["xy"][a:b] = out["state"][a:b, :2]
            lists = lists_by_step.get(k, [])
            if lists:
                acc, ranks = self._observe(lists, f"ParticleFusionFilter.step {self.num_steps + k}")
                out["ranks"][k] = ranks
                out["accepted"][k] = acc
                out["xy"][k], out["cov"][k], out["state"][k] = self.position, self.covariance, self.state
            i0 = k + 1
        self.num_steps += m
        return out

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
