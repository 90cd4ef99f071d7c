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
chi-square threshold (``gate="chi2"``) or the paper's radius ``|z - x| < T = sqrt(trace P_pos) + gamma``
on the clusters of the whole list (``gate="paper"``), then against ``max_gate_m``, ``min_support``
and the two-fix confirmation (``confirm_above_m``) with either gate; the accepted cluster with the
largest rank weight x likelihood (``select="likelihood"``) or the best-ranked one (``"rank"``)
updates the filter with its own ``R`` (from the cluster's spread). Several lists on one step are
gated in turn, each against the state (and radius) the previous one left.

Offline smoothing (``smoother="rts"``) runs filterpy's Rauch-Tung-Striebel smoother over the
recorded filter states (see :func:`rts_smooth`); the filter itself stays causal, so the
streaming localiser always reports the filtered positions.
"""
from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numba as nb
import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter

from src.fusion.block import BlockRunFilter
from src.fusion.gating import Cluster, chi2_gate, cluster_candidates, select_cluster

__all__ = ["ExtendedFusionFilter", "rts_smooth", "H_POS"]

H_POS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  #: position measurement matrix


def _hj(x: np.ndarray) -> np.ndarray:
    return H_POS


def _hx(x: np.ndarray) -> np.ndarray:
    return x[:2]



@nb.njit(cache=True)
def _segment_kernel(L, psi, hv, x, P, prev_hv, heading_rw2, scale_rw2, sigma_l_frac):  # pragma: no cover - numba
    """Closed-form prediction of ``m`` steps without updates (the EKF's predict, step by step in one pass).

    With ``P = [[A, B], [B^T, D]]`` (position / parameter blocks) and ``F_i = [[I, G_i], [0, I]]``,
    ``G_i = [[-s L sin, L cos], [s L cos, L sin]](psi_i + delta)``, the recursion ``P_i = F_i P_{i-1} F_i^T
    + Q_i`` is ``D_i = D_{i-1} + Qd_i``, ``B_i = B_{i-1} + G_i D_{i-1}``, ``A_i = A_{i-1} + G_i B_{i-1}^T +
    B_{i-1} G_i^T + G_i D_{i-1} G_i^T + Qp_i`` (delta and s keep their means between updates). ``Qp`` is
    :func:`src.fusion.ges.step_noise` rotated into the map frame: along ``(sigma_l_frac s L)^2``, cross
    ``sigma_psi^2 (s L)^2``; ``Qd = diag(heading_rw^2 L + max(0, sigma_psi,i^2 - sigma_psi,i-1^2),
    scale_rw^2 L)``. Returns positions (m, 2), position covariances (m, 2, 2, symmetrised), the last
    ``P`` (4, 4), the distance walked ``sum s L``, and the per-step ``G, Qp, Qd, B, D`` (m, 2, 2).
    """
    m = L.shape[0]
    d, s = x[2], x[3]
    pos = np.empty((m, 2))
    A = np.empty((m, 2, 2))
    G = np.empty((m, 2, 2))
    Qp = np.empty((m, 2, 2))
    Qd = np.zeros((m, 2, 2))
    B = np.empty((m, 2, 2))
    D = np.empty((m, 2, 2))
    px, py = x[0], x[1]
    a00, a01, a10, a11 = P[0, 0], P[0, 1], P[1, 0], P[1, 1]
    b00, b01, b10, b11 = P[0, 2], P[0, 3], P[1, 2], P[1, 3]
    d00, d01, d10, d11 = P[2, 2], P[2, 3], P[3, 2], P[3, 3]
    hp = prev_hv
    walked = 0.0
    for i in range(m):
        ph = psi[i] + d
        c, sn = math.cos(ph), math.sin(ph)
        sl = s * L[i]
        walked += sl
        px += sl * c
        py += sl * sn
        g00, g01, g10, g11 = -sl * sn, L[i] * c, sl * c, L[i] * sn
        along = (sigma_l_frac * sl) ** 2
        cross = hv[i] * sl ** 2
        q00 = along * c * c + cross * sn * sn
        q11 = along * sn * sn + cross * c * c
        q01 = (along - cross) * c * sn
        qd0 = heading_rw2 * L[i] + max(0.0, hv[i] - hp)
        qd1 = scale_rw2 * L[i]
        hp = hv[i]
        # G D_prev, G B_prev^T, (G D_prev) G^T
        e00, e01 = g00 * d00 + g01 * d10, g00 * d01 + g01 * d11
        e10, e11 = g10 * d00 + g11 * d10, g10 * d01 + g11 * d11
        t00, t01 = g00 * b00 + g01 * b01, g00 * b10 + g01 * b11
        t10, t11 = g10 * b00 + g11 * b01, g10 * b10 + g11 * b11
        u00, u01 = e00 * g00 + e01 * g01, e00 * g10 + e01 * g11
        u10, u11 = e10 * g00 + e11 * g01, e10 * g10 + e11 * g11
        a00 += t00 + t00 + u00 + q00
        a01 += t01 + t10 + u01 + q01
        a10 += t10 + t01 + u10 + q01
        a11 += t11 + t11 + u11 + q11
        b00 += e00
        b01 += e01
        b10 += e10
        b11 += e11
        d00 += qd0
        d11 += qd1
        pos[i, 0], pos[i, 1] = px, py
        off = 0.5 * (a01 + a10)
        A[i, 0, 0], A[i, 0, 1], A[i, 1, 0], A[i, 1, 1] = a00, off, off, a11
        G[i, 0, 0], G[i, 0, 1], G[i, 1, 0], G[i, 1, 1] = g00, g01, g10, g11
        Qp[i, 0, 0], Qp[i, 0, 1], Qp[i, 1, 0], Qp[i, 1, 1] = q00, q01, q01, q11
        Qd[i, 0, 0], Qd[i, 1, 1] = qd0, qd1
        B[i, 0, 0], B[i, 0, 1], B[i, 1, 0], B[i, 1, 1] = b00, b01, b10, b11
        D[i, 0, 0], D[i, 0, 1], D[i, 1, 0], D[i, 1, 1] = d00, d01, d10, d11
    P_new = np.empty((4, 4))
    P_new[0, 0], P_new[0, 1], P_new[1, 0], P_new[1, 1] = a00, a01, a10, a11
    if m:
        P_new[:2, :2] = A[m - 1]
    P_new[0, 2], P_new[0, 3], P_new[1, 2], P_new[1, 3] = b00, b01, b10, b11
    P_new[2, 0], P_new[3, 0], P_new[2, 1], P_new[3, 1] = b00, b01, b10, b11
    P_new[2, 2], P_new[2, 3], P_new[3, 2], P_new[3, 3] = d00, d01, d10, d11
    return pos, A, P_new, walked, G, Qp, Qd, B, D


class ExtendedFusionFilter(BlockRunFilter):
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
        self._pending: tuple[np.ndarray, np.ndarray] | None = None  # fixes held back for two-fix confirmation
        self._walked = 0.0  # metres walked since the last accepted fix (for max_gate_m + gate_growth)
        self.num_steps = 0
        self.record = record
        self.history: dict[str, list[np.ndarray]] = {"x": [ekf.x.copy()], "P": [ekf.P.copy()], "F": [], "Q": []}
        self._last_xy = start.copy()
        self._obs_var = float(cfg.obs_std) ** 2  # per-axis fix variance, adapted to the innovations (obs_adapt)

    # -- state ---------------------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        return self.ekf.x[:2, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        return self.ekf.P[:2, :2].copy()

    @property
    def obs_std(self) -> float:
        """The fix std (m) in use: ``cfg.obs_std``, or its innovation-adapted value with ``cfg.obs_adapt > 0``."""
        return math.sqrt(self._obs_var)

    def _adapt_obs(self, z: np.ndarray, x_pred: np.ndarray, P_pred: np.ndarray) -> None:
        """Innovation-based fix noise (``cfg.obs_adapt`` = EMA weight per accepted fix): the squared
        innovation minus what the prediction explains, ``(|nu|^2 - trace P^-) / 2`` per axis, never
        below ``obs_std^2`` nor above ``obs_adapt_max^2``, averaged over the accepted fixes."""
        a = self.cfg.obs_adapt
        if a <= 0:
            return
        nu = z.reshape(2) - x_pred
        r2 = min(max(0.5 * (float(nu @ nu) - float(np.trace(P_pred))), self.cfg.obs_std ** 2),
                 self.cfg.obs_adapt_max ** 2)
        self._obs_var = (1.0 - a) * self._obs_var + a * r2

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
    def _thresholds(self, A: np.ndarray) -> np.ndarray:
        """Gate radius (m) per predicted position covariance ``A`` (m, 2, 2): paper
        ``sqrt(trace A) + gamma``; chi2 ``sqrt(gate * lambda_max(A + R))`` (the radius along the most
        uncertain direction)."""
        if self._gate is None:
            return np.sqrt(A[:, 0, 0] + A[:, 1, 1]) + self.cfg.gamma
        r = self._obs_var
        a, b, d = A[:, 0, 0] + r, A[:, 0, 1], A[:, 1, 1] + r
        lam = 0.5 * (a + d) + np.sqrt(0.25 * (a - d) ** 2 + b * b)
        return np.sqrt(self._gate * lam)

    def _select(self, cands: np.ndarray, threshold: float) -> tuple[Any, int]:
        cfg = self.cfg
        c = cands[: cfg.top_k]
        mode = cfg.mode
        if mode == "none":
            return None, -1
        if mode == "top1":  # the fix variance in use (innovation-adapted with obs_adapt > 0)
            return (c[0], np.eye(2) * self._obs_var), 0
        if mode == "voted":
            from src.fusion.kalman import RANK_VOTED, voted_position

            return (voted_position(c, **cfg.voting), np.eye(2) * self._obs_var), RANK_VOTED
        x = self.ekf.x[:2, 0]
        P_pos = self.ekf.P[:2, :2]
        cl = cluster_candidates(c, cfg.cluster_radius, self.obs_std)
        ok = np.ones(len(cl), dtype=bool)
        if cfg.gate == "paper":  # the paper's radius on the clusters of the whole list (the list's own ranks)
            ok &= np.linalg.norm(cl.z - x, axis=1) < threshold
        if cfg.max_gate_m is not None:
            ok &= np.linalg.norm(cl.z - x, axis=1) < cfg.max_gate_m + cfg.gate_growth * self._walked
        support = cl.weight >= cfg.min_support * cl.weight.sum()
        if cfg.confirm_above_m is not None and threshold > cfg.confirm_above_m:
            idx = np.flatnonzero(ok & (cl.weight >= cfg.confirm_support * cl.weight.sum()))
            sub = Cluster(cl.z[idx], cl.R[idx], cl.weight[idx], cl.best_rank[idx], cl.size[idx])
            return self._confirm(sub, x, P_pos, support[idx])
        ok &= support
        idx = np.flatnonzero(ok)
        if not len(idx):
            return None, -1
        sub = Cluster(cl.z[idx], cl.R[idx], cl.weight[idx], cl.best_rank[idx], cl.size[idx])
        self._pending = (sub.z.copy(), x.copy())
        j = self._pick(sub, x, P_pos)
        if j is None:
            return None, -1
        return (sub.z[j], sub.R[j]), int(sub.best_rank[j])

    def _pick(self, cl: Cluster, x: np.ndarray, P_pos: np.ndarray) -> int | None:
        """Index of the cluster ``cfg.select`` takes among ``cl`` (clusters in rank order): "likelihood"
        the gated one with the largest rank weight x innovation likelihood (:func:`select_cluster`),
        "rank" the best-ranked one in the chi-square gate (the paper's rule; with ``gate="paper"`` the
        clusters are already inside its radius: the first). None when none passes."""
        if getattr(self.cfg, "select", "likelihood") != "rank":
            return select_cluster(cl, x, P_pos, self._gate)[0]
        if not len(cl):
            return None
        if self._gate is None:
            return 0
        S = P_pos[None] + cl.R
        nu = cl.z - x
        d2 = np.einsum("ki,kij,kj->k", nu, np.linalg.inv(S), nu)
        inside = np.flatnonzero(d2 < self._gate)
        return int(inside[0]) if len(inside) else None

    def _confirm(self, cl: Cluster, x: np.ndarray, P_pos: np.ndarray, support: np.ndarray) -> tuple[Any, int]:
        """Two-fix consistency: the best gated cluster (by ``cfg.select``, as in :meth:`_select`: first
        among the confirmed clusters, then among the supported ones) is *confirmed* when its offset from one of the
        gated clusters of the previous beacon matches the PDR displacement since then (within
        ``confirm_tol_m``). Confirmed fixes update the whole state; unconfirmed ones only the position
        (the heading offset and scale are held, Schmidt "consider" update), so a lone wrong fix can
        shift the track but cannot turn it. ``support``: which clusters carry ``min_support`` of the
        list's rank weight; a confirmed cluster needs none (two beacons agreeing is the evidence), an
        unconfirmed one does."""
        cfg = self.cfg
        if not len(cl):  # nothing in the gate: the list carries no information, the held fixes stay
            return None, -1
        pend, self._pending = self._pending, (cl.z.copy(), x.copy())
        if pend is not None:
            z1, x1 = pend
            mis = np.linalg.norm((cl.z[:, None, :] - z1[None]) - (x - x1), axis=2).min(axis=1)
            good = np.flatnonzero(mis < cfg.confirm_tol_m)
            if len(good):
                sub = Cluster(cl.z[good], cl.R[good], cl.weight[good], cl.best_rank[good], cl.size[good])
                k = self._pick(sub, x, P_pos)
                if k is not None:
                    return (sub.z[k], sub.R[k], True), int(sub.best_rank[k])
        idx = np.flatnonzero(support)
        if not len(idx):
            return None, -1
        sub = Cluster(cl.z[idx], cl.R[idx], cl.weight[idx], cl.best_rank[idx], cl.size[idx])
        j = self._pick(sub, x, P_pos)
        if j is None:
            return None, -1
        return (sub.z[j], sub.R[j], False), int(sub.best_rank[j])

    def _predict(self, L: np.ndarray, psi: np.ndarray, hv: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predict ``m`` steps without updates in closed form (:func:`_segment_kernel`, numba).

        Returns positions (m, 2), position covariances (m, 2, 2) and gate radii (m,).
        """
        cfg, ekf = self.cfg, self.ekf
        m = len(L)
        if self._prev_hv is None:
            if not self._heading_var0_set:
                ekf.P[2, 2] = hv[0]
                self.history["P"][0][2, 2] = hv[0]
            self._prev_hv = float(hv[0])
        x = ekf.x[:, 0]
        pos, A, P_new, walked, G, Qp, Qd, B, D = _segment_kernel(
            L, psi, hv, np.ascontiguousarray(x), np.ascontiguousarray(ekf.P), self._prev_hv,
            cfg.heading_rw ** 2, cfg.scale_rw ** 2, cfg.sigma_l_frac)
        ekf.x[:2, 0] = pos[-1]
        self._walked += walked
        ekf.P = P_new
        self._prev_hv = float(hv[-1])
        if self.record:
            h = self.history
            F = np.broadcast_to(np.eye(4), (m, 4, 4)).copy()
            F[:, :2, 2:] = G
            Q = np.zeros((m, 4, 4))
            Q[:, :2, :2], Q[:, 2:, 2:] = Qp, Qd
            Pm = np.empty((m, 4, 4))
            Pm[:, :2, :2], Pm[:, :2, 2:], Pm[:, 2:, :2], Pm[:, 2:, 2:] = A, B, B.transpose(0, 2, 1), D
            Xm = np.empty((m, 4, 1))
            Xm[:, :2, 0], Xm[:, 2, 0], Xm[:, 3, 0] = pos, x[2], x[3]
            h["F"].extend(F)
            h["Q"].extend(Q)
            h["x"].extend(Xm)
            h["P"].extend(Pm)
        return pos, A, self._thresholds(A)

    def _position_update(self, z: np.ndarray, R: np.ndarray) -> None:
        """Update the position only (Kalman gain rows of heading offset and scale set to zero; Joseph
        form keeps the covariance consistent with that sub-optimal gain)."""
        ekf = self.ekf
        P = ekf.P
        S = P[:2, :2] + R
        K = np.zeros((4, 2))
        K[:2] = P[:2, :2] @ np.linalg.inv(S)
        ekf.x = ekf.x + K @ (z - ekf.x[:2])
        IKH = np.eye(4) - K @ H_POS
        P = IKH @ P @ IKH.T + K @ R @ K.T
        ekf.P = 0.5 * (P + P.T)

    def _bound_parameters(self) -> None:
        """Clip the heading offset and step scale to ``heading_max`` / ``scale_max`` after an update."""
        cfg, x = self.cfg, self.ekf.x
        if cfg.heading_max is not None:
            x[2, 0] = float(np.clip(x[2, 0], -cfg.heading_max, cfg.heading_max))
        if cfg.scale_max is not None:
            x[3, 0] = float(np.clip(x[3, 0], 1.0 - cfg.scale_max, 1.0 + cfg.scale_max))

    def _shift_pending(self, delta: np.ndarray) -> None:
        """Move the held beacon's reference position by a correction of the state, so that at the next
        beacon ``x - x1`` is the displacement the filter predicts since that beacon (not that plus the
        correction the held fix itself made)."""
        if self._pending is not None:
            z1, x1 = self._pending
            self._pending = (z1, x1 + delta)

    def _threshold_now(self) -> float:
        """Gate radius (m) of the current position covariance (each list on a step meets the state the
        previous list's update left, as in the paper's filter)."""
        return float(self._thresholds(self.ekf.P[None, :2, :2])[0])

    def _update(self, lists: Iterable[np.ndarray], where: str) -> tuple[bool, list[int]]:
        """Gate and apply each candidate list in turn, each against the state (and gate radius) left
        by the previous one. Returns whether any was accepted and the used rank per list."""
        from src.fusion.kalman import _check_candidates

        ekf = self.ekf
        accepted, ranks = False, []
        for cands in lists:
            sel, rank = self._select(_check_candidates(cands, where), self._threshold_now())
            ranks.append(rank)
            if sel is None:
                continue
            z, R = sel[0], sel[1]
            z = np.asarray(z, dtype=np.float64).reshape(2, 1)
            x_pred, P_pred = ekf.x[:2, 0].copy(), ekf.P[:2, :2].copy()
            if len(sel) > 2 and not sel[2]:
                self._position_update(z, np.asarray(R, dtype=np.float64))
            else:
                ekf.update(z, _hj, _hx, R=R)
            self._bound_parameters()
            self._shift_pending(ekf.x[:2, 0] - x_pred)
            self._adapt_obs(z, x_pred, P_pred)
            self._walked = 0.0
            accepted = True
        return accepted, ranks

    def run(self, length: np.ndarray, heading: np.ndarray, heading_var: np.ndarray,
            lists_by_step: dict[int, list[np.ndarray]]) -> dict[str, Any]:
        """Fuse ``m`` steps; ``lists_by_step[i]`` are the candidate lists observed on step ``i``.

        Segments between observation steps are predicted in closed form (:meth:`_predict`), so a
        30-minute walk takes milliseconds. Returns ``xy`` (m, 2), ``cov`` (m, 2, 2), ``state``
        (m, 4), ``accepted`` (m,), ``thresholds`` (m,) and ``ranks`` {step: [rank per list]}.
        """
        L, psi, hv = self._block_inputs(length, heading, heading_var)
        m = len(L)
        out = self._block_output(m)
        ends = sorted(k for k in lists_by_step if 0 <= k < m and len(lists_by_step[k]))
        if not ends or ends[-1] != m - 1:
            ends.append(m - 1)
        a = self.cfg.smoothing
        i0 = 0
        for k in ends if m else []:
            pos, A, thr = self._predict(L[i0:k + 1], psi[i0:k + 1], hv[i0:k + 1])
            sl = slice(i0, k + 1)
            out["xy"][sl], out["cov"][sl], out["thresholds"][sl] = pos, A, thr
            out["state"][sl, :2] = pos
            out["state"][sl, 2:] = self.ekf.x[2:, 0]
            lists = lists_by_step.get(k, [])
            if lists:
                prev = pos[-2] if k > i0 else self._last_xy
                acc, ranks = self._update(lists, f"ExtendedFusionFilter.step {self.num_steps + k}")
                out["ranks"][k] = ranks
                if acc:
                    out["accepted"][k] = True
                    if a < 1.0:
                        before = self.ekf.x[:2, 0].copy()
                        self.ekf.x[:2, 0] = a * self.ekf.x[:2, 0] + (1.0 - a) * prev
                        self._shift_pending(self.ekf.x[:2, 0] - before)
                    out["xy"][k], out["cov"][k], out["state"][k] = self.position, self.covariance, self.state
                    if self.record:
                        self.history["x"][-1] = self.ekf.x.copy()
                        self.history["P"][-1] = self.ekf.P.copy()
            self._last_xy = out["xy"][k].copy()
            i0 = k + 1
        self.num_steps += m
        return out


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
    # pinv: F P F^T + Q is singular when a parameter has no noise at all (scale_std0 = scale_rw = 0, or
    # the heading's); the pseudo-inverse then leaves that parameter as filtered (equal to inv otherwise)
    ys, ps, _, _ = KalmanFilter(dim_x=4, dim_z=2).rts_smoother(Y[:, :, None], P, Fs=Fs, Qs=Qs, inv=np.linalg.pinv)
    return ys[:, :, 0] + m, ps
