"""Kalman fusion of PDR steps with visual place-recognition candidates (paper 2.4, Algorithm 1).

:func:`fuse` is the one entry point of every fusion method; ``FusionConfig.filter`` picks the
filter (:func:`make_filter`): ``"ekf"`` (default, :mod:`src.fusion.ekf`: position + heading offset
+ step-length scale, chi-square gate over candidate clusters), ``"pf"`` (:mod:`src.fusion.particle`)
or ``"kf"``, the paper's position-only filter described below (``fusion=paper``,
:func:`paper_config`).

State ``x = p`` is the 2-D position (metres, x = east, y = north), ``A = H = I``
(filterpy ``KalmanFilter(dim_x=2, dim_z=2)``). For every PDR step ``i``:

1. **Predict** with the step as control input, ``B = I``::

       u_i = L_i [cos psi_i, sin psi_i]      (psi: radians, counter-clockwise from east)
       x   = x + u_i,     P = P + Q_i,
       Q_i = R(psi_i) diag(sigma_L^2, q_cross,i) R(psi_i)^T,   sigma_L = 0.15 L_i

   i.e. the step-length error acts along the walking direction and the heading error across it.
   ``q_cross,i = sigma_psi^2 L_i^2`` in the paper's model (``heading_error="white"``); in the
   default ``"bias"`` model the heading error is correlated since the last accepted update and
   ``q_cross,i = (c_i + sigma_psi L_i)^2 - c_i^2`` with ``c`` the accumulated cross-track std (see
   :mod:`src.fusion.ges` for the evidence). ``trace(Q_i)`` is the GES increment, so the GES
   accumulator equals ``trace(P^-)`` at every step.
2. **Gross-error-suppressed update** (``mode="ges"``) when a visual observation falls on this step:
   take the top-``top_k`` (25) candidate positions in rank order and update with the FIRST one
   closer than the GES threshold ``T`` to the prediction (``z = candidate``, ``R = obs_std^2 I``).
   None closer: no update. After an accepted update the GES accumulation restarts from
   ``trace(P^+)`` (see :mod:`src.fusion.ges` for why).
3. **Low-pass smoothing** at a step with an accepted update: ``x = a x + (1 - a) x_{i-1}`` with
   ``x_{i-1}`` the fused position before the step (``a = smoothing``; 1 disables it). The
   covariance is left at the Kalman posterior. Smoothing is not applied at steps without an
   update (with ``a < 1`` it would shorten every PDR step by the factor ``a``) unless
   ``smooth_every_step`` is set.

Ablation modes: ``"ges"`` (above), ``"top1"`` (update with the rank-1 candidate every time, no
gate), ``"voted"`` (update with the voted reference position of the top-``top_k`` list every
time, :func:`src.retrieval.voting.reference_position`) and ``"none"`` (pure PDR, no updates).

Observations fall on the first step whose time is at or after the observation time (or on an
explicit step index). Several observations on one step are applied in the order given, each
gated against the state left by the previous one.

filterpy pitfall: ``batch_filter`` breaks on 1-D ``z`` in filterpy 2.0.0, so the loop below calls
``predict``/``update`` itself with column vectors.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields
from typing import Any, Iterable, Sequence

import numpy as np
from filterpy.kalman import KalmanFilter

from src.fusion.ges import HEADING_ERROR_MODELS, GESThreshold, step_noise
from src.utils.errors import DataError

__all__ = ["FusionConfig", "Observation", "FusionResult", "StepOutcome", "FusionFilter", "fuse", "make_filter",
           "step_process_noise", "voted_position", "paper_config", "pf_config", "PF_OVERRIDES",
           "default_config", "DEFAULT_OVERRIDES", "MODES", "FILTERS", "RANK_NONE", "RANK_VOTED"]

MODES = ("ges", "top1", "voted", "none")
FILTERS = ("ekf", "pf", "kf", "imm")   #: extended (default), particle, the paper's position-only Kalman filter,
#: two-track multiple-model bank of extended filters (src.fusion.imm; needs both PDR tracks: fuse(..., alt=))
GATES = ("chi2", "paper")
SMOOTHERS = ("none", "rts")
RANK_NONE = -1    #: no update from this observation (rejected by GES, mode "none", or never reached)
RANK_VOTED = -2   #: updated with the voted reference position (mode "voted")
SEED_MAX = 2**32 - 1   #: the largest FusionConfig.seed (numpy's RandomState takes [0, 2**32 - 1])


@dataclass
class FusionConfig:
    """Parameters of the fusion (all lengths in metres).

    Parameters
    ----------
    filter : "ekf" (dataclass default: position + heading offset + step-length scale, :mod:`src.fusion.ekf`),
        "imm" (``fusion=default``, :func:`default_config`: one such EKF on each of the two PDR tracks, the
        more probable by the fixes reported; ``fuse(..., alt=)``), "pf" (particle filter over the same
        state, mixture likelihood, :mod:`src.fusion.particle`) or "kf" (the paper's position-only filter,
        this module; ``fusion=paper``).
    mode : "ges" (gated: gross-error suppression) | "top1" | "voted" | "none".
    heading_error : "bias" (default; heading error correlated since the last accepted update,
        cross-track std grows linearly with distance) or "white" (the paper's per-step
        independent accumulation ``sigma_p^2 += sigma_L^2 + sigma_psi^2 L^2``).
    gamma : GES margin, half the spacing of adjacent beacons (reference image positions).
    sigma_l_frac : step-length standard deviation as a fraction of the step length (paper: 0.15).
    obs_std : standard deviation of a visual fix, ``R = obs_std^2 I``.
    init_std : standard deviation of the start position, ``P_0 = init_std^2 I``.
    smoothing : (kf / ekf) low-pass factor ``a`` of ``x = a x + (1 - a) x_{i-1}`` at updates (1 = off).
    smooth_every_step : also smooth at steps without an update (shrinks PDR steps by ``a``).
    top_k : number of ranked candidates considered per observation (paper: 25).
    voting : keyword arguments for :func:`src.retrieval.voting.reference_position` (mode "voted").
    gate : (ekf / imm) "chi2": innovation test, squared Mahalanobis distance of a candidate cluster
        below the chi-square quantile ``gate_prob`` (2 dof); "paper": the paper's radius
        ``T = sqrt(trace P) + gamma`` on the clusters of the whole list (``max_gate_m``, ``select``,
        ``min_support`` and ``confirm_above_m`` apply with either gate). The "kf" filter always uses the
        paper's radius.
    gate_prob : chi-square gate probability.
    cluster_radius : (ekf / imm) candidates within this distance of a better-ranked one are scored
        together (:mod:`src.fusion.gating`); 0 = rank order only. The particle filter has no gate, no
        clusters and no ``mode``: every candidate enters its mixture likelihood (``outlier_prob``).
    heading_std0 : (ekf / pf) start std of the heading offset (rad); None = the PDR's own yaw std at
        the first step.
    heading_rw : (ekf / pf) heading-offset random walk (rad per sqrt(metre walked)).
    scale_std0, scale_rw : (ekf / pf) start std of the step-length scale and its random walk (per
        sqrt(metre)).
    max_gate_m : (ekf) upper bound (m) on the innovation of an accepted cluster, whatever the
        covariance says (the paper's GES idea on top of the chi-square test), plus ``gate_growth``
        times the distance walked since the last accepted fix (the PDR's error growth); None = no bound.
    select : (ekf) "likelihood": among the gated clusters the one with the largest rank
        weight x innovation likelihood; "rank": the best-ranked gated cluster (the paper's GES rule;
        with ``confirm_above_m``: the best-ranked confirmed one, else the best-ranked supported one).
    min_support : (ekf) a cluster is accepted only if its rank weight is at least this share of the
        whole list's weight (a lone low-ranked candidate near the prediction is no evidence).
    heading_max, scale_max : (ekf) bounds on ``|delta|`` (rad) and ``|s - 1|`` after an update (what
        the PDR error model allows; one wrong fix cannot swing them further); None = unbounded.
    confirm_above_m : (ekf) when the gate radius exceeds this (m), two-fix consistency: a fix is
        *confirmed* when its offset from a gated cluster of the previous beacon agrees with the
        displacement the filter predicts in between within ``confirm_tol_m``. A confirmed fix updates the
        whole state; an unconfirmed one only the position (heading offset and scale held). None = off
        (every accepted fix updates the whole state).
    confirm_tol_m : (ekf) tolerance of that two-fix consistency test (m).
    confirm_support : (ekf) the rank-weight share a *confirmed* cluster needs (``min_support`` is
        for unconfirmed ones).
    smoother : (ekf) "none" (causal) or "rts" (offline Rauch-Tung-Striebel over the whole walk; batch
        :func:`fuse` only, the streaming localiser stays causal).
    particles : (pf) number of particles.
    outlier_prob : (pf) weight of the outlier component of the mixture likelihood.
    seed : (pf) random seed.
    imm_switch, imm_outlier, imm_clutter_area, imm_prior, imm_output : (imm: the two-track bank of
        :mod:`src.fusion.imm`) Markov switching probability before each list, outlier weight and its
        uniform density ``1 / imm_clutter_area`` (m^2) in a list's likelihood, start probability of the
        first track, and the reported estimate ("map": the more probable filter's; "mean": the mixture).
    obs_adapt, obs_adapt_max : (ekf / imm) EMA weight per accepted fix of the innovation-adapted fix
        variance (0 = ``obs_std`` fixed) and the largest adapted std (m).
    """

    filter: str = "ekf"
    mode: str = "ges"
    heading_error: str = "bias"
    gamma: float = 2.5
    sigma_l_frac: float = 0.15
    obs_std: float = 1.5
    init_std: float = 0.5
    smoothing: float = 1.0
    smooth_every_step: bool = False
    top_k: int = 25
    voting: dict[str, Any] = field(default_factory=dict)
    gate: str = "chi2"
    gate_prob: float = 0.999
    cluster_radius: float = 8.0
    heading_std0: float | None = 0.1
    heading_rw: float = 0.02
    scale_std0: float = 0.02
    scale_rw: float = 0.004
    max_gate_m: float | None = 15.0
    select: str = "likelihood"
    gate_growth: float = 0.05
    min_support: float = 0.0
    heading_max: float | None = 0.35
    scale_max: float | None = 0.15
    confirm_above_m: float | None = 0.0
    confirm_tol_m: float = 5.0
    confirm_support: float = 0.0
    smoother: str = "none"
    particles: int = 1000
    outlier_prob: float = 0.1
    seed: int = 0
    imm_switch: float = 0.05
    imm_outlier: float = 0.1
    imm_clutter_area: float = 2500.0
    imm_prior: float = 0.5
    imm_output: str = "map"
    obs_adapt: float = 0.0
    obs_adapt_max: float = 10.0

    def __post_init__(self) -> None:
        for f in fields(self):  # the type first: '2', None or true is no number (the checks below would raise raw)
            v = getattr(self, f.name)
            if f.type in ("float", "float | None", "int") and not (v is None and f.type == "float | None") \
                    and (not isinstance(v, numbers.Real) or isinstance(v, (bool, np.bool_))):
                raise ValueError(f"FusionConfig.{f.name} must be a number{' or null' if f.type == 'float | None' else ''}"
                                 f", got {v!r}")
        if not isinstance(self.seed, numbers.Integral) or not 0 <= self.seed <= SEED_MAX:
            raise ValueError(f"FusionConfig.seed must be an integer in [0, {SEED_MAX}], got {self.seed!r}")
        self.seed = int(self.seed)
        if self.filter not in FILTERS:
            raise ValueError(f"FusionConfig.filter must be one of {FILTERS}, got {self.filter!r}")
        if self.gate not in GATES:
            raise ValueError(f"FusionConfig.gate must be one of {GATES}, got {self.gate!r}")
        if self.smoother not in SMOOTHERS:
            raise ValueError(f"FusionConfig.smoother must be one of {SMOOTHERS}, got {self.smoother!r}")
        if self.smooth_every_step and self.filter != "kf":
            raise ValueError(f"FusionConfig.smooth_every_step needs filter=kf, got filter={self.filter!r}")
        if self.smoothing < 1.0 and self.filter in ("imm", "pf"):
            raise ValueError(f"FusionConfig.smoothing (the paper's low-pass) applies to filter=kf or ekf, not "
                             f"filter={self.filter!r}; set smoothing=1")
        if self.smoother == "rts" and self.filter != "ekf":
            raise ValueError(f"FusionConfig.smoother=rts needs filter=ekf, got filter={self.filter!r}")
        if not 0.0 < self.gate_prob < 1.0:
            raise ValueError(f"FusionConfig.gate_prob must be in (0, 1), got {self.gate_prob!r}")
        for name in ("imm_switch", "imm_outlier", "imm_prior"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"FusionConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not 0.0 <= self.obs_adapt <= 1.0:
            raise ValueError(f"FusionConfig.obs_adapt must be in [0, 1], got {self.obs_adapt!r}")
        if not (self.obs_adapt_max > 0 and math.isfinite(self.obs_adapt_max)):
            raise ValueError(f"FusionConfig.obs_adapt_max must be > 0, got {self.obs_adapt_max!r}")
        if self.imm_output not in ("mean", "map"):
            raise ValueError(f"FusionConfig.imm_output must be 'mean' or 'map', got {self.imm_output!r}")
        if not (self.imm_clutter_area > 0 and math.isfinite(self.imm_clutter_area)):
            raise ValueError(f"FusionConfig.imm_clutter_area must be > 0, got {self.imm_clutter_area!r}")
        if not 0.0 <= self.outlier_prob < 1.0:
            raise ValueError(f"FusionConfig.outlier_prob must be in [0, 1), got {self.outlier_prob!r}")
        # 1000.7 is no particle count; one particle is renormalised to weight 1 after every list, so no fix
        # could move it while the result reported the fixes as used (review 9)
        if self.particles != int(self.particles) or int(self.particles) < 2:
            raise ValueError(f"FusionConfig.particles must be an integer >= 2 (one particle cannot weigh a fix), "
                             f"got {self.particles!r}")
        self.particles = int(self.particles)
        if self.heading_std0 is not None and not (self.heading_std0 >= 0 and math.isfinite(self.heading_std0)):
            raise ValueError(f"FusionConfig.heading_std0 must be finite and >= 0 (or null), got {self.heading_std0!r}")
        for name in ("max_gate_m", "heading_max", "scale_max", "confirm_above_m"):
            v = getattr(self, name)
            if v is not None and not (v >= 0 and math.isfinite(v)):
                raise ValueError(f"FusionConfig.{name} must be finite and >= 0 (or null), got {v!r}")
        if self.select not in ("likelihood", "rank"):
            raise ValueError(f"FusionConfig.select must be 'likelihood' or 'rank', got {self.select!r}")
        for name in ("min_support", "confirm_support"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"FusionConfig.{name} must be in [0, 1), got {getattr(self, name)!r}")
        for name in ("cluster_radius", "heading_rw", "scale_std0", "scale_rw", "confirm_tol_m", "gate_growth"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"FusionConfig.{name} must be finite and >= 0, got {getattr(self, name)!r}")
        if self.mode not in MODES:
            raise ValueError(f"FusionConfig.mode must be one of {MODES}, got {self.mode!r}")
        if self.heading_error not in HEADING_ERROR_MODELS:
            raise ValueError(f"FusionConfig.heading_error must be one of {HEADING_ERROR_MODELS}, "
                             f"got {self.heading_error!r}")
        for name in ("gamma", "sigma_l_frac", "init_std"):
            if not (getattr(self, name) >= 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"FusionConfig.{name} must be finite and >= 0, got {getattr(self, name)!r}")
        if not (self.obs_std > 0 and math.isfinite(self.obs_std)):
            raise ValueError(f"FusionConfig.obs_std must be > 0, got {self.obs_std!r}")
        if not 0.0 < self.smoothing <= 1.0:
            raise ValueError(f"FusionConfig.smoothing must be in (0, 1], got {self.smoothing!r}")
        if self.top_k != int(self.top_k) or int(self.top_k) < 1:
            raise ValueError(f"FusionConfig.top_k must be an integer >= 1, got {self.top_k!r}")
        self.top_k = int(self.top_k)
        self.voting = dict(self.voting or {})


@dataclass
class Observation:
    """Ranked visual candidates observed at time ``t`` (s) or at PDR step index ``step``.

    ``candidates`` is (K, 2) reference positions, best first.
    """

    candidates: np.ndarray
    t: float | None = None
    step: int | None = None

    def __post_init__(self) -> None:
        if (self.t is None) == (self.step is None):
            raise ValueError("Observation needs exactly one of t (seconds) or step (index)")


@dataclass
class StepOutcome:
    """What one fused step produced."""

    xy: np.ndarray            #: (2,) fused position after the step
    cov: np.ndarray           #: (2, 2) position covariance after the step
    threshold: float          #: GES threshold T used at this step (before any reset)
    accepted: bool            #: whether any visual update was applied
    ranks: list[int]          #: used candidate rank per observation on this step (RANK_NONE / RANK_VOTED)


@dataclass
class FusionResult:
    """Fused trajectory.

    Attributes
    ----------
    xy : (S+1, 2) positions, ``xy[0]`` = start, ``xy[i+1]`` after step ``i``.
    cov : (S+1, 2, 2) position covariances.
    t : (S+1,) times in seconds (``t[0]`` = start time, ``t[i+1]`` = time of step ``i``).
    accepted : (S,) bool, a visual update was applied at step ``i``.
    thresholds : (S,) GES threshold ``T`` at each step (computed in every mode).
    used_rank : (n_obs,) int, candidate rank (0-based) used for each observation in input order;
        ``RANK_NONE`` (-1) no update, ``RANK_VOTED`` (-2) voted position.
    obs_step : (n_obs,) int, step each observation was applied at (-1: after the last step).
    mode : fusion mode.
    """

    xy: np.ndarray
    cov: np.ndarray
    t: np.ndarray
    accepted: np.ndarray
    thresholds: np.ndarray
    used_rank: np.ndarray
    obs_step: np.ndarray
    mode: str
    state: np.ndarray | None = None          #: (S+1, 4) [x, y, heading offset, scale] (ekf / pf)
    filtered_xy: np.ndarray | None = None    #: (S+1, 2) causal positions when ``xy`` is RTS-smoothed


def step_process_noise(length: float, heading: float, heading_var: float, sigma_l_frac: float,
                       cross_std_before: float | None = None) -> np.ndarray:
    """Process noise of one step in the east/north frame (2, 2); its trace is the GES increment.

    Along-track variance ``(sigma_l_frac L)^2``; cross-track ``sigma_psi^2 L^2`` (white model,
    ``cross_std_before=None``) or ``(c + sigma_psi L)^2 - c^2`` with ``c = cross_std_before``
    (bias model).
    """
    return _rotate(heading, *step_noise(length, heading_var, sigma_l_frac, cross_std_before))


def _rotate(heading: float, along: float, cross: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    return rot @ np.diag([along, cross]) @ rot.T


def voted_position(candidates: np.ndarray, **kwargs: Any) -> np.ndarray:
    """Voted reference position of a ranked candidate list (mode ``"voted"``).

    Thin adapter over :func:`src.retrieval.voting.reference_position` (the location that appears
    most often among the top-25; ``kwargs`` such as ``radius`` / ``mode`` are passed through).
    """
    from src.retrieval.voting import reference_position

    return np.asarray(reference_position(candidates, **kwargs), dtype=np.float64).reshape(2)


def _check_candidates(candidates: Any, where: str) -> np.ndarray:
    c = np.asarray(candidates, dtype=np.float64)
    if c.ndim == 1 and c.shape == (2,):
        c = c[None, :]
    if c.ndim != 2 or c.shape[1] != 2 or len(c) == 0:
        raise ValueError(f"{where}: candidates must be a non-empty (K, 2) array, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{where}: candidates contain non-finite positions")
    return c


class FusionFilter:
    """Step-by-step fusion state: one filterpy Kalman filter plus the GES accumulator.

    Both the batch :func:`fuse` and :class:`src.fusion.streaming.StreamingLocalizer` drive this
    class through :meth:`step`, so they produce identical numbers.

    Parameters
    ----------
    cfg : fusion parameters.
    start_xy : (2,) start position (m).
    start_cov : (2, 2) start covariance; default ``cfg.init_std^2 I``.
    """

    def __init__(self, cfg: FusionConfig, start_xy: Sequence[float] | np.ndarray,
                 start_cov: np.ndarray | None = None):
        self.cfg = cfg
        start = np.asarray(start_xy, dtype=np.float64).reshape(-1)
        if start.shape != (2,) or not np.all(np.isfinite(start)):
            raise ValueError(f"FusionFilter: start_xy must be two finite numbers, got {start_xy!r}")
        kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=2)
        kf.x = start.reshape(2, 1).copy()
        kf.F = np.eye(2)
        kf.H = np.eye(2)
        kf.B = np.eye(2)
        kf.R = np.eye(2) * cfg.obs_std ** 2
        kf.P = (np.eye(2) * cfg.init_std ** 2 if start_cov is None
                else np.asarray(start_cov, dtype=np.float64).reshape(2, 2).copy())
        self.kf = kf
        self.ges = GESThreshold(cfg.gamma, cfg.sigma_l_frac, init_var=float(np.trace(kf.P)),
                                heading_error=cfg.heading_error)
        self.num_steps = 0

    @property
    def position(self) -> np.ndarray:
        """(2,) current fused position."""
        return self.kf.x[:, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        """(2, 2) current position covariance."""
        return self.kf.P.copy()

    def _select(self, cands: np.ndarray) -> tuple[np.ndarray | None, int]:
        """Pick the observation ``z`` for this candidate list according to the mode."""
        mode = self.cfg.mode
        c = cands[: self.cfg.top_k]
        if mode == "none":
            return None, RANK_NONE
        if mode == "top1":
            return c[0], 0
        if mode == "voted":
            return voted_position(c, **self.cfg.voting), RANK_VOTED
        dist = np.linalg.norm(c - self.kf.x[:, 0], axis=1)
        ok = np.flatnonzero(dist < self.ges.value)
        if len(ok) == 0:
            return None, RANK_NONE
        return c[ok[0]], int(ok[0])

    def step(self, length: float, heading: float, heading_var: float,
             candidate_lists: Iterable[np.ndarray] = ()) -> StepOutcome:
        """Fuse one PDR step and the candidate lists observed on it.

        Parameters
        ----------
        length : step length ``L`` (m).
        heading : heading ``psi`` (rad, counter-clockwise from east).
        heading_var : yaw variance of the step (rad^2).
        candidate_lists : ranked (K, 2) candidate positions of each observation on this step.
        """
        where = f"FusionFilter.step {self.num_steps}"
        if not (math.isfinite(length) and math.isfinite(heading) and math.isfinite(heading_var)) \
                or length < 0 or heading_var < 0:
            raise ValueError(f"{where}: bad step (length={length!r}, heading={heading!r}, "
                             f"heading_var={heading_var!r})")
        kf, cfg = self.kf, self.cfg
        prev = kf.x.copy()
        u = np.array([[length * math.cos(heading)], [length * math.sin(heading)]])
        along, cross = self.ges.increments(length, heading_var)
        kf.predict(u=u, Q=_rotate(heading, along, cross))
        threshold = self.ges.step(length, heading_var)
        accepted = False
        ranks: list[int] = []
        for cands in candidate_lists:
            z, rank = self._select(_check_candidates(cands, where))
            ranks.append(rank)
            if z is None:
                continue
            kf.update(np.asarray(z, dtype=np.float64).reshape(2, 1))
            self.ges.reset(float(np.trace(kf.P)))
            accepted = True
        if accepted or cfg.smooth_every_step:
            a = cfg.smoothing
            kf.x = a * kf.x + (1.0 - a) * prev
        self.num_steps += 1
        return StepOutcome(self.position, self.covariance, threshold, accepted, ranks)


def _steps_of(pdr: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    try:
        length = np.asarray(pdr.length, dtype=np.float64).ravel()
        heading = np.asarray(pdr.heading, dtype=np.float64).ravel()
        heading_var = np.asarray(pdr.heading_var, dtype=np.float64).ravel()
        step_t = np.asarray(pdr.step_t, dtype=np.float64).ravel()
        xy = np.asarray(pdr.xy, dtype=np.float64)
    except AttributeError as e:
        raise ValueError(f"fuse: PDR result lacks a field ({e})") from None
    n = len(length)
    if not (len(heading) == len(heading_var) == len(step_t) == n) or xy.shape != (n + 1, 2):
        raise ValueError(f"fuse: inconsistent PDR result (length {length.shape}, heading {heading.shape}, "
                         f"heading_var {heading_var.shape}, step_t {step_t.shape}, xy {xy.shape})")
    if not np.all(np.isfinite(step_t)):
        i = int(np.flatnonzero(~np.isfinite(step_t))[0])
        raise DataError(None, f"fuse: PDR step time {i} is {float(step_t[i])} (step times must be finite)")
    if n > 1 and np.any(np.diff(step_t) < 0):
        raise ValueError("fuse: PDR step times are not sorted")
    return length, heading, heading_var, step_t, xy


def _as_observation(o: Any) -> Observation:
    if isinstance(o, Observation):
        return o
    try:
        key, cands = o
    except (TypeError, ValueError):
        raise ValueError(f"fuse: an observation must be Observation or (step_index|time, candidates), got {o!r}") \
            from None
    if isinstance(key, (bool, np.bool_)):
        raise ValueError("fuse: observation key must be an int step index or a float time, got a bool")
    if isinstance(key, (int, np.integer)):
        return Observation(cands, step=int(key))
    return Observation(cands, t=float(key))


def fuse(pdr: Any, observations: Iterable[Any], cfg: FusionConfig, start_xy: Sequence[float] | None = None,
         start_cov: np.ndarray | None = None, start_t: float | None = None, alt: Any = None) -> FusionResult:
    """Fuse a PDR trajectory with visual observations (batch Algorithm 1).

    Parameters
    ----------
    pdr : a :class:`src.pdr.pipeline.PDRResult` (or anything with ``step_t, length, heading,
        heading_var`` (S,) and ``xy`` (S+1, 2)).
    observations : :class:`Observation` items or ``(key, candidates)`` tuples; an ``int`` key is a
        step index (0..S-1), a ``float`` key a time in seconds (applied at the first step with
        ``step_t >= t``; later than the last step: never applied). ``candidates`` is (K, 2), best first.
    cfg : fusion parameters.
    start_xy : start position, default ``pdr.xy[0]``.
    start_cov : start covariance, default ``cfg.init_std^2 I``.
    start_t : time of the start position (``t[0]``), default ``pdr.start_t`` (a PDRResult's: the time
        ``xy[0]`` holds at) if present, else ``pdr.t_samples[0]`` if present, else the first step time.
    alt : the other PDR track (same step times, its own lengths and headings: ``run_pdr_pair``'s ``"PDR"``
        when ``pdr`` is the MDR-PDR); required by ``filter="imm"`` (:mod:`src.fusion.imm`), ignored otherwise.

    Returns
    -------
    FusionResult
    """
    length, heading, heading_var, step_t, xy = _steps_of(pdr)
    n = len(length)
    obs = [_as_observation(o) for o in observations]
    obs_step = np.full(len(obs), -1, dtype=np.int64)
    for j, o in enumerate(obs):
        if o.step is not None:
            if not 0 <= o.step < n:
                raise ValueError(f"fuse: observation {j} has step index {o.step}, outside 0..{n - 1}")
            obs_step[j] = o.step
        else:
            if not math.isfinite(o.t):
                raise ValueError(f"fuse: observation {j} has time {o.t!r}; a finite time (or a step index) is needed")
            k = int(np.searchsorted(step_t, o.t, side="left"))
            obs_step[j] = k if k < n else -1
    by_step: dict[int, list[int]] = {}
    for j, k in enumerate(obs_step):
        if k >= 0:
            by_step.setdefault(int(k), []).append(j)

    tracks = None
    if cfg.filter == "imm":
        if alt is None:
            raise ValueError("fuse: filter='imm' needs the other PDR track (alt=, e.g. run_pdr_pair(...)['PDR'])")
        a_len, a_head, a_hv, a_t, _ = _steps_of(alt)
        # the same step times; each filter runs on its own track's lengths and headings (the Madgwick heading
        # modes give lengths a few mm apart: the vertical acceleration depends on the attitude filter)
        if len(a_len) != n or not np.allclose(a_t, step_t):
            why = f"{len(a_len)} steps vs {n}" if len(a_len) != n else "the step times differ"
            raise ValueError(f"fuse: filter='imm': the alt PDR track must have the same steps ({why})")
        tracks = [(length, heading, heading_var), (a_len, a_head, a_hv)]
    filt = make_filter(cfg, xy[0] if start_xy is None else start_xy, start_cov, record=cfg.smoother == "rts")
    out_state = np.empty((n + 1, 4)) if cfg.filter != "kf" else None
    if out_state is not None:
        out_state[0] = filt.state
    out_xy = np.empty((n + 1, 2))
    out_cov = np.empty((n + 1, 2, 2))
    out_xy[0], out_cov[0] = filt.position, filt.covariance
    accepted = np.zeros(n, dtype=bool)
    thresholds = np.empty(n)
    used_rank = np.full(len(obs), RANK_NONE, dtype=np.int64)
    if hasattr(filt, "run"):  # extended filters: whole segments between observations at once
        lists = {i: [obs[j].candidates for j in js] for i, js in by_step.items()}
        r = filt.run(tracks, lists) if tracks is not None else filt.run(length, heading, heading_var, lists)
        out_xy[1:], out_cov[1:], accepted[:], thresholds[:] = r["xy"], r["cov"], r["accepted"], r["thresholds"]
        out_state[1:] = r["state"]
        for i, js in by_step.items():
            for j, rk in zip(js, r["ranks"].get(i, [])):
                used_rank[j] = rk
    for i in range(n if not hasattr(filt, "run") else 0):
        js = by_step.get(i, [])
        res = filt.step(float(length[i]), float(heading[i]), float(heading_var[i]),
                        [obs[j].candidates for j in js])
        out_xy[i + 1], out_cov[i + 1] = res.xy, res.cov
        if out_state is not None:
            out_state[i + 1] = filt.state
        accepted[i] = res.accepted
        thresholds[i] = res.threshold
        for j, r in zip(js, res.ranks):
            used_rank[j] = r
    if start_t is None:
        start_t = getattr(pdr, "start_t", None)   # PDRResult: the time xy[0] holds at
    if start_t is None:
        ts = getattr(pdr, "t_samples", None)
        start_t = float(ts[0]) if ts is not None and len(ts) else (float(step_t[0]) if n else 0.0)
    t = np.concatenate([[float(start_t)], step_t])
    filtered = None
    if cfg.smoother == "rts":
        from src.fusion.ekf import rts_smooth

        xs, ps = rts_smooth(filt.history)
        filtered, out_xy, out_cov, out_state = out_xy, xs[:, :2].copy(), ps[:, :2, :2].copy(), xs
    return FusionResult(out_xy, out_cov, t, accepted, thresholds, used_rank, obs_step, cfg.mode,
                        state=out_state, filtered_xy=filtered)


def paper_config(**overrides: Any) -> FusionConfig:
    """The paper's fusion (``fusion=paper``, conf/fusion/paper.yaml): position-only KF + GES, low-pass 0.8."""
    base = dict(filter="kf", mode="ges", heading_error="bias", gamma=2.5, sigma_l_frac=0.15, obs_std=1.0,
                init_std=0.5, smoothing=0.8, gate="paper")
    base.update(overrides)
    return FusionConfig(**base)


#: what ``fusion=pf`` (conf/fusion/pf.yaml) changes from the defaults: the particle filter keeps its
#: diversity through a wider heading random walk (chosen on the training routes Trial01-04 as the rest)
PF_OVERRIDES: dict[str, Any] = {"filter": "pf", "heading_rw": 0.05, "heading_std0": 0.2, "scale_std0": 0.05,
                                "scale_rw": 0.01, "obs_std": 1.5}


#: what ``fusion=default`` (conf/fusion/default.yaml) changes from the dataclass defaults (which are the
#: one-track EKF's, usable with a single PDR): the two-track bank and its fix std (F4, issue 11)
DEFAULT_OVERRIDES: dict[str, Any] = {"filter": "imm", "obs_std": 2.5}


def default_config(**overrides: Any) -> FusionConfig:
    """``fusion=default``: the two-track EKF bank (:mod:`src.fusion.imm`; ``fuse(..., alt=the other PDR)``)."""
    return FusionConfig(**{**DEFAULT_OVERRIDES, **overrides})


def pf_config(**overrides: Any) -> FusionConfig:
    """The particle filter's configuration (``fusion=pf``): the defaults plus :data:`PF_OVERRIDES`."""
    return FusionConfig(**{**PF_OVERRIDES, **overrides})


def _check_start_cov(start_cov: Any) -> np.ndarray | None:
    """``start_cov`` as a (2, 2) array; a non-finite, asymmetric or indefinite one is an error (a NaN
    covariance would otherwise reject every fix without a word)."""
    if start_cov is None:
        return None
    C = np.asarray(start_cov, dtype=np.float64)
    if C.shape not in ((2, 2), (4,)):
        raise ValueError(f"start_cov must be a (2, 2) covariance, got shape {C.shape}")
    C = C.reshape(2, 2)
    if not (np.all(np.isfinite(C)) and np.allclose(C, C.T, rtol=1e-9, atol=1e-12)
            and np.linalg.eigvalsh(0.5 * (C + C.T)).min() >= 0.0):
        raise ValueError(f"start_cov must be a finite, symmetric, positive semi-definite (2, 2) matrix, got "
                         f"{C.tolist()}")
    return C


def make_filter(cfg: FusionConfig, start_xy: Sequence[float] | np.ndarray, start_cov: np.ndarray | None = None,
                record: bool = False) -> Any:
    """The step-by-step filter ``cfg.filter`` selects (all share ``step(...) -> StepOutcome``)."""
    start_cov = _check_start_cov(start_cov)
    if cfg.filter == "kf":
        return FusionFilter(cfg, start_xy, start_cov)
    if cfg.filter == "imm":
        from src.fusion.imm import MultiModelFusionFilter

        return MultiModelFusionFilter(cfg, start_xy, start_cov)
    if cfg.filter == "ekf":
        from src.fusion.ekf import ExtendedFusionFilter

        return ExtendedFusionFilter(cfg, start_xy, start_cov, record=record)
    from src.fusion.particle import ParticleFusionFilter

    return ParticleFusionFilter(cfg, start_xy, start_cov)
