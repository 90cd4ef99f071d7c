"""Extended Kalman fusion: position + heading offset + step-length scale (``fusion.filter=ekf``).

The paper's filter (:class:`src.fusion.kalman.FusionFilter`, ``A = H = I``) keeps only the
position, so a visual fix moves the point but keeps the heading error that put it there. A fix
every few tens of metres also tells *which way* and *how far* the PDR was wrong; this filter
keeps both in the state (filterpy ``ExtendedKalmanFilter``, ``dim_x = 4``)::

    X = [x, y, delta, s]        delta: heading offset (rad, added to the PDR heading)
                                s:     step-length scale (multiplies the PDR step length)

Per PDR step ``(L, psi, sigma_psi^2)``::

    x' = x + s L cos(psi + delta),   y' = y + s L sin(psi + delta),   delta' = delta,  s' = s
    F  = d f / d X   (the position rows depend on delta and s)
    Q  = R(psi + delta) diag((sigma_l_frac s L)^2, sigma_psi^2 (s L)^2) R^T  (white step noise, the
         PDR's own variances; the same formula as the paper's filter: src.fusion.ges.step_noise)
         (+) q_delta = heading_rw^2 L + max(0, sigma_psi,i^2 - sigma_psi,i-1^2)   (heading offset
             random walk per metre walked, plus any growth of the PDR's own yaw variance)
         (+) q_s = scale_rw^2 L

Visual observations are gated as an innovation test (:mod:`src.fusion.gating`): the top-k list
is clustered, each cluster's innovation is tested against ``S = P_pos + R_cluster`` with a
chi-square threshold (``gate="chi2"``) or the paper's radius ``T = sqrt(trace P_pos) + gamma``
(``gate="paper"``), and the accepted cluster with the largest rank weight x likelihood updates the
filter with its own ``R`` (from the cluster's spread).

Offline smoothing (``smoother="rts"``) runs filterpy's Rauch-Tung-Striebel smoother over the
recorded filter states (see :func:`rts_smooth`); the filter itself stays causal, so the
streaming localiser always reports the filtered positions.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from src.fusion.gating import chi2_gate, cluster_candidates, select_cluster
from src.fusion.ges import step_noise

__all__ = ["ExtendedFusionFilter", "rts_smooth", "H_POS"]

H_POS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  #: position measurement matrix


def _hj(x: np.ndarray) -> np.ndarray:
    return H_POS


def _hx(x: np.ndarray) -> np.ndarray:
    return x[:2]


class ExtendedFusionFilter:
    """Step-by-step extended filter; same interface as :class:`src.fusion.kalman.FusionFilter`.

    Parameters
    ----------
    cfg : :class:`src.fusion.kalman.FusionConfig` (``filter="ekf"``).
    start_xy : (2,) start position (m).
    start_cov : (2, 2) start position covariance; default ``cfg.init_std^2 I``.
    record : keep per-step (x^+, P^+, F, Q) for :func:`rts_smooth`.
    """

    def __init__(self, cfg: Any, start_xy: Sequence[float] | np.ndarray, start_cov: np.ndarray | None = None,
                 record: bool = False):
        self.cfg = cfg
        start = np.asarray(start_xy, dtype=np.float64).reshape(-1)
        if start.shape != (2,) or not np.all(np.isfinite(start)):
            raise ValueError(f"ExtendedFusionFilter: start_xy must be two finite numbers, got {start_xy!r}")
        ekf = ExtendedKalmanFilter(dim_x=4, dim_z=2)
        ekf.x = np.array([[start[0]], [start[1]], [0.0], [1.0]])
        P = np.zeros((4, 4))
        P[:2, :2] = (np.eye(2) * cfg.init_std ** 2 if start_cov is None
                     else np.asarray(start_cov, dtype=np.float64).reshape(2, 2))
        P[3, 3] = cfg.scale_std0 ** 2
        self._heading_var0_set = cfg.heading_std0 is not None
        P[2, 2] = cfg.heading_std0 ** 2 if self._heading_var0_set else 0.0
        ekf.P = P
        ekf.R = np.eye(2) * cfg.obs_std ** 2
        self.ekf = ekf
        self._gate = chi2_gate(cfg.gate_prob) if cfg.gate == "chi2" else None
        self._prev_hv: float | None = None
        self.num_steps = 0
        self.record = record
        self.history: dict[str, list[np.ndarray]] = {"x": [ekf.x.copy()], "P": [ekf.P.copy()], "F": [], "Q": []}

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        return self.ekf.x[:2, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        return self.ekf.P[:2, :2].copy()

    @property
    def heading_offset(self) -> float:
        return float(self.ekf.x[2, 0])

    @property
    def scale(self) -> float:
        return float(self.ekf.x[3, 0])

    @property
    def state(self) -> np.ndarray:
        """(4,) ``[x, y, heading offset, scale]``."""
        return self.ekf.x[:, 0].copy()

    # -- one step ------------------------------------------------------------------------
    def _threshold(self, P_pos: np.ndarray) -> float:
        """Gate radius (m): paper ``sqrt(trace P) + gamma``; chi2: ``sqrt(gate * lambda_max(P + R))``."""
        if self._gate is None:
            return math.sqrt(P_pos[0, 0] + P_pos[1, 1]) + self.cfg.gamma
        S = P_pos + self.ekf.R
        a, b, d = S[0, 0], S[0, 1], S[1, 1]
        lam = 0.5 * (a + d) + math.sqrt(0.25 * (a - d) ** 2 + b * b)
        return math.sqrt(self._gate * lam)

    def _select(self, cands: np.ndarray, threshold: float) -> tuple[Any, int]:
        cfg = self.cfg
        c = cands[: cfg.top_k]
        mode = cfg.mode
        if mode == "none":
            return None, -1
        if mode == "top1":
            return (c[0], self.ekf.R), 0
        if mode == "voted":
            from src.fusion.kalman import RANK_VOTED, voted_position

            return (voted_position(c, **cfg.voting), self.ekf.R), RANK_VOTED
        x = self.ekf.x[:2, 0]
        P_pos = self.ekf.P[:2, :2]
        if cfg.gate == "paper":
            dist = np.linalg.norm(c - x, axis=1)
            ok = np.flatnonzero(dist < threshold)
            c = c[ok] if len(ok) else c[:0]
            if not len(c):
                return None, -1
            clusters = cluster_candidates(c, cfg.cluster_radius, cfg.obs_std)
            best, _ = select_cluster(clusters, x, P_pos, None)
            return (best.z, best.R), int(ok[best.best_rank])
        clusters = cluster_candidates(c, cfg.cluster_radius, cfg.obs_std)
        best, _ = select_cluster(clusters, x, P_pos, self._gate)
        if best is None:
            return None, -1
        return (best.z, best.R), best.best_rank

    def step(self, length: float, heading: float, heading_var: float,
             candidate_lists: Iterable[np.ndarray] = ()):
        """Fuse one PDR step and the candidate lists observed on it (returns a ``StepOutcome``)."""
        from src.fusion.kalman import StepOutcome, _check_candidates

        where = f"ExtendedFusionFilter.step {self.num_steps}"
        if not (math.isfinite(length) and math.isfinite(heading) and math.isfinite(heading_var)) \
                or length < 0 or heading_var < 0:
            raise ValueError(f"{where}: bad step (length={length!r}, heading={heading!r}, "
                             f"heading_var={heading_var!r})")
        cfg, ekf = self.cfg, self.ekf
        if self._prev_hv is None:
            if not self._heading_var0_set:
                ekf.P[2, 2] = heading_var
                self.history["P"][0][2, 2] = heading_var
            self._prev_hv = heading_var
        x = ekf.x
        d, s = float(x[2, 0]), float(x[3, 0])
        psi = heading + d
        c, sn = math.cos(psi), math.sin(psi)
        sl = s * length
        F = np.eye(4)
        F[0, 2], F[1, 2] = -sl * sn, sl * c
        F[0, 3], F[1, 3] = length * c, length * sn
        along, cross = step_noise(sl, heading_var, cfg.sigma_l_frac)
        Q = np.zeros((4, 4))
        ca, cs = c * c, sn * sn
        Q[0, 0] = along * ca + cross * cs
        Q[1, 1] = along * cs + cross * ca
        Q[0, 1] = Q[1, 0] = (along - cross) * c * sn
        Q[2, 2] = cfg.heading_rw ** 2 * length + max(0.0, heading_var - self._prev_hv)
        Q[3, 3] = cfg.scale_rw ** 2 * length
        self._prev_hv = heading_var
        prev = x[:2].copy()
        x[0, 0] += sl * c
        x[1, 0] += sl * sn
        ekf.P = F @ ekf.P @ F.T + Q
        threshold = self._threshold(ekf.P[:2, :2])
        accepted = False
        ranks: list[int] = []
        for cands in candidate_lists:
            sel, rank = self._select(_check_candidates(cands, where), threshold)
            ranks.append(rank)
            if sel is None:
                continue
            z, R = sel
            ekf.update(np.asarray(z, dtype=np.float64).reshape(2, 1), _hj, _hx, R=R)
            accepted = True
        if (accepted or cfg.smooth_every_step) and cfg.smoothing < 1.0:
            a = cfg.smoothing
            ekf.x[:2] = a * ekf.x[:2] + (1.0 - a) * prev
        if self.record:
            h = self.history
            h["x"].append(ekf.x.copy())
            h["P"].append(ekf.P.copy())
            h["F"].append(F)
            h["Q"].append(Q)
        self.num_steps += 1
        return StepOutcome(ekf.x[:2, 0].copy(), ekf.P[:2, :2].copy(), threshold, accepted, ranks)


def rts_smooth(history: dict[str, list[np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel smoothing of a recorded extended filter run (filterpy ``rts_smoother``).

    filterpy's smoother is linear (it predicts ``F x``), while the step model is not
    (``f(x) = x + s L u(psi + delta)``). It is applied to the deviations ``y_k = x_k - m_k`` with
    ``m_0 = 0``, ``m_{k+1} = f(x_k) - F_k x_k + F_k m_k``: then ``F_k y_k = f(x_k) - m_{k+1}`` and
    the linear RTS recursion on ``y`` is exactly the extended RTS recursion on ``x``
    (``x^s_k = x_k + K_k (x^s_{k+1} - f(x_k))``, ``K_k = P_k F_k^T (F_k P_k F_k^T + Q_k)^-1``).

    Parameters
    ----------
    history : ``ExtendedFusionFilter(record=True).history``: ``x`` (S+1 of (4, 1)), ``P`` (S+1 of
        (4, 4)), ``F`` and ``Q`` (S of (4, 4)); ``x[k+1]`` is the filtered state after step ``k``.

    Returns
    -------
    smoothed states (S+1, 4) and covariances (S+1, 4, 4).
    """
    X = np.asarray(history["x"], dtype=np.float64)[:, :, 0]
    P = np.asarray(history["P"], dtype=np.float64)
    n = len(X)
    if n < 2:
        return X.copy(), P.copy()
    Fk = np.asarray(history["F"], dtype=np.float64)
    Qk = np.asarray(history["Q"], dtype=np.float64)
    # f(x_k) from the recorded steps: the predicted mean of step k is x_{k+1} before its update, which
    # the filter does not keep; rebuild it from F (position rows: dx = F[:2, 3] * s, as s L u).
    fx = X[:-1].copy()
    fx[:, 0] += Fk[:, 0, 3] * X[:-1, 3]
    fx[:, 1] += Fk[:, 1, 3] * X[:-1, 3]
    m = np.zeros_like(X)
    for k in range(n - 1):
        m[k + 1] = fx[k] - Fk[k] @ X[k] + Fk[k] @ m[k]
    Y = X - m
    # filterpy pairs Fs[k + 1] / Qs[k + 1] with the transition k -> k+1 (Fs[0] is unused)
    Fs = np.concatenate([np.eye(4)[None], Fk], axis=0)
    Qs = np.concatenate([np.zeros((1, 4, 4)), Qk], axis=0)
    ys, ps, _, _ = KalmanFilter(dim_x=4, dim_z=2).rts_smoother(Y[:, :, None], P, Fs=Fs, Qs=Qs)
    return ys[:, :, 0] + m, ps
