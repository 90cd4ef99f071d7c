"""Semi-real ablation of the fusion: real IMU walk + ground-truth points, simulated VPR candidates.

Protocol (one seed)
-------------------
* The ground-truth points ``gt (P, 3) [t, east, north]`` of a recording are split: every
  ``obs_every``-th point (from ``obs_offset``) gets a simulated visual observation; the remaining
  points but the first (the start, below) are held out and scored.
* At an observation point with true position ``g`` a ranked list of ``k`` (25) candidate
  positions is drawn (:func:`simulate_candidates`): with probability ``p`` rank 1 is the right
  place (``g`` plus the offset of the nearest reference image, ``N(0, true_noise^2)``);
  otherwise rank 1 is a wrong place -- a *confusable* place (another ground-truth point, i.e. a
  real spot of the same venue) or a random far position. Lower ranks mix near misses (a few
  metres from ``g``: neighbouring reference images), confusable places and random far
  positions; when rank 1 is wrong, further images of that wrong place also fill lower ranks
  (``wrong_cluster_frac``) and the right place appears at rank 2..``true_rank_max`` with
  probability ``true_in_list``.
* Every method starts at the first ground-truth point at its time (the known start of an IPIN
  walk); the PDR steps before it are dropped.
* Errors are taken at the held-out points' timestamps (trajectory linearly interpolated).

Methods: ``PDR`` (PDR without MDR, no vision), ``MDR-PDR`` (no vision), ``PDR-VPR (top1)`` (MDR-PDR
updated with the rank-1 candidate every time, no GES), ``PDR-VPR (voted)`` (voted position every
time, no GES) and ``PDR-VPR (GES)`` (Algorithm 1): the paper's position-only filter
(``fusion=paper``) on the MDR-PDR. With its ``heading_error="bias"``, ``compare_white=True`` adds
``... (top1, white model)`` and ``... (GES, white model)``: the same two with the paper's per-step
independent error accumulation. Then the extended filters (:mod:`src.fusion.ekf`,
:mod:`src.fusion.particle`, :mod:`src.fusion.imm`) on the MDR-PDR (``ext_base``; chosen on the training routes):
``PDR-VPR (EKF)`` (the default fusion, causal: with ``filter="imm"`` one EKF on ``ext_base`` and one on the other PDR
track, the more probable by its fix likelihoods reported), ``PDR-VPR (EKF, one track)`` (the EKF on ``ext_base``
alone), ``PDR-VPR (PF)`` (particle filter, causal) and ``PDR-VPR (EKF + RTS, offline)`` (the one-track EKF
smoothed over the whole recorded walk). The competition metric is the 75th
percentile of the errors; it is reported per seed and as mean / std over seeds, plus the
pooled errors over all seeds (used for the CDF plot).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from src.fusion.kalman import (PF_OVERRIDES, FusionConfig, FusionResult, Observation, default_config, fuse,
                               paper_config)
from src.localization.metrics import percentile, summarize
from src.utils.trajectory import position_errors

__all__ = ["DEFAULT_METHOD", "SimConfig", "simulate_candidates", "simulate_observations", "trim_pdr", "TrimmedPDR",
           "run_semireal", "sweep_p", "markdown_table", "run_recording", "run_folder", "find_recordings", "log_names",
           "check_split", "METHODS"]

DEFAULT_METHOD = "PDR-VPR (EKF)"   #: the default fusion (fusion=default): two-track EKF bank (filter=imm) on both PDRs
ONE_TRACK_METHOD = "PDR-VPR (EKF, one track)"  #: the single extended filter on ext_base (filter=ekf)
METHODS = ("PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (voted)", "PDR-VPR (GES)", DEFAULT_METHOD, ONE_TRACK_METHOD,
           "PDR-VPR (PF)", "PDR-VPR (EKF + RTS, offline)")
CDF_METHODS = ("PDR", "MDR-PDR", "PDR-VPR (top1)", "PDR-VPR (GES)", DEFAULT_METHOD, "PDR-VPR (PF)")
#: the paper's position-only filter (fusion=paper) on the MDR-PDR: (name, overrides of the paper config)
_FUSED = (("PDR-VPR (top1)", {"mode": "top1"}), ("PDR-VPR (voted)", {"mode": "voted"}),
          ("PDR-VPR (GES)", {"mode": "ges"}))
_FUSED_WHITE = (("PDR-VPR (top1, white model)", {"mode": "top1", "heading_error": "white"}),
                ("PDR-VPR (GES, white model)", {"mode": "ges", "heading_error": "white"}))
#: the extended filters (fusion=default / pf) on ``ext_base``: (name, overrides of the extended config;
#: the particle filter's row takes conf/fusion/pf.yaml's own heading random walk and fix std, PF_OVERRIDES; a
#: fix_std=<m> sets its fix std too: see _pf_row)
#: (the default row is the composed filter when it is "imm" or "ekf", else fusion=default's: see run_semireal)
_EXTENDED = ((DEFAULT_METHOD, {"smoother": "none"}),
             (ONE_TRACK_METHOD, {"filter": "ekf", "smoother": "none"}),
             ("PDR-VPR (PF)", {**PF_OVERRIDES, "smoother": "none"}),
             ("PDR-VPR (EKF + RTS, offline)", {"filter": "ekf", "smoother": "rts"}))


@dataclass
class SimConfig:
    """How simulated VPR candidate lists are drawn (lengths in metres).

    Parameters
    ----------
    p : probability that rank 1 is the right place.
    k : candidates per list.
    obs_every, obs_offset : ground-truth points ``obs_offset, obs_offset + obs_every, ...`` get
        an observation; the others are scored, except point 0 (the start of every track).
    true_noise : std of the right place around the truth (reference image offset).
    near_miss_frac : probability that a lower-rank candidate is a near miss.
    near_miss_min, near_miss_max : distance range of near misses from the truth.
    confusable_frac : probability that a wrong candidate (rank 1 when wrong, or a lower rank that
        is not a near miss) is a confusable place: another ground-truth point (+ ``true_noise``).
    far_min : random far positions are at least this far from the truth.
    area_margin : random far positions are uniform over the ground-truth bounding box grown by this.
    true_in_list : when rank 1 is wrong, probability that the right place is at a lower rank.
    true_rank_max : lowest (1-based) rank the right place is put at in that case.
    wrong_cluster_frac : when rank 1 is wrong, probability that a lower rank is another reference
        image of that wrong place (within ``near_miss_max``): a confusable place is retrieved with
        several of its images, as the right place is, so voting cannot trivially outvote it.
    """

    p: float = 0.7
    k: int = 25
    obs_every: int = 2
    obs_offset: int = 0
    true_noise: float = 1.0
    near_miss_frac: float = 0.3
    near_miss_min: float = 1.5
    near_miss_max: float = 5.0
    confusable_frac: float = 0.5
    far_min: float = 10.0
    area_margin: float = 20.0
    true_in_list: float = 0.8
    true_rank_max: int = 5
    wrong_cluster_frac: float = 0.3

    def __post_init__(self) -> None:
        for name in ("p", "near_miss_frac", "confusable_frac", "true_in_list", "wrong_cluster_frac"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"SimConfig.{name} must be a probability in [0, 1], got {v!r}")
        if self.k < 1 or self.obs_every < 1 or self.obs_offset < 0 or self.true_rank_max < 2:
            raise ValueError("SimConfig: k >= 1, obs_every >= 1, obs_offset >= 0, true_rank_max >= 2 required")
        if not 0 <= self.near_miss_min <= self.near_miss_max or self.far_min < 0 or self.true_noise < 0:
            raise ValueError("SimConfig: need 0 <= near_miss_min <= near_miss_max, far_min >= 0, true_noise >= 0")


def _far(rng: np.random.Generator, g: np.ndarray, lo: np.ndarray, hi: np.ndarray, far_min: float) -> np.ndarray:
    for _ in range(1000):
        c = rng.uniform(lo, hi)
        if np.linalg.norm(c - g) >= far_min:
            return c
    ang = rng.uniform(0, 2 * math.pi)  # box too small: put it on the far_min circle
    return g + far_min * np.array([math.cos(ang), math.sin(ang)])


def simulate_candidates(rng: np.random.Generator, truth: np.ndarray, places: np.ndarray, cfg: SimConfig,
                        bounds: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, int]:
    """One ranked candidate list (k, 2) for the true position ``truth``.

    Parameters
    ----------
    rng : random generator (all randomness comes from it).
    truth : (2,) true position.
    places : (M, 2) confusable places (other ground-truth points; those within ``true_noise`` +
        1 m of the truth are ignored).
    cfg : simulation parameters.
    bounds : (lo (2,), hi (2,)) box for random far positions.

    Returns
    -------
    candidates (k, 2) and the 0-based rank of the right place (-1 if absent).
    """
    g = np.asarray(truth, dtype=np.float64)
    places = np.asarray(places, dtype=np.float64).reshape(-1, 2)
    conf = places[np.linalg.norm(places - g, axis=1) > cfg.true_noise + 1.0]
    lo, hi = bounds

    def right() -> np.ndarray:
        return g + rng.normal(0.0, cfg.true_noise, 2)

    def wrong() -> np.ndarray:
        if len(conf) and rng.random() < cfg.confusable_frac:
            return conf[rng.integers(len(conf))] + rng.normal(0.0, cfg.true_noise, 2)
        return _far(rng, g, lo, hi, cfg.far_min)

    def lower() -> np.ndarray:
        if rng.random() < cfg.near_miss_frac:
            ang = rng.uniform(0, 2 * math.pi)
            r = rng.uniform(cfg.near_miss_min, cfg.near_miss_max)
            return g + r * np.array([math.cos(ang), math.sin(ang)])
        return wrong()

    cands = np.empty((cfg.k, 2))
    true_rank = -1
    wrong_place: np.ndarray | None = None
    if rng.random() < cfg.p:
        cands[0], true_rank = right(), 0
    else:
        cands[0] = wrong_place = wrong()
    for r in range(1, cfg.k):
        if wrong_place is not None and rng.random() < cfg.wrong_cluster_frac:
            ang = rng.uniform(0, 2 * math.pi)  # another reference image of the wrong place
            cands[r] = wrong_place + rng.uniform(0.0, cfg.near_miss_max) * np.array([math.cos(ang), math.sin(ang)])
        else:
            cands[r] = lower()
    if true_rank < 0 and cfg.k > 1 and rng.random() < cfg.true_in_list:
        true_rank = int(rng.integers(1, min(cfg.true_rank_max, cfg.k)))
        cands[true_rank] = right()
    return cands, true_rank


def _split(n_points: int, cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    obs = np.arange(cfg.obs_offset, n_points, cfg.obs_every)
    # point 0 is the start (every method starts there, error 0 by construction): never scored
    held = np.setdiff1d(np.arange(1, n_points), obs)
    if len(obs) == 0 or len(held) == 0:
        raise ValueError(f"semi-real split of {n_points} ground-truth points leaves no observation or no "
                         f"held-out point (obs_every={cfg.obs_every}, obs_offset={cfg.obs_offset})")
    return obs, held


def check_split(recording: str | Path, n_points: int, cfg: SimConfig) -> None:
    """:func:`_split` of a recording's ``n_points`` ground-truth points, checked right after loading it:
    nothing to observe or to score -> :class:`DataError` naming the recording."""
    from src.utils.errors import DataError

    try:
        _split(n_points, cfg)
    except ValueError as exc:
        raise DataError(recording, str(exc)) from None


def simulate_observations(gt_points: np.ndarray, cfg: SimConfig, seed: int) -> tuple[list[Observation], np.ndarray]:
    """Candidate lists at the observation points of ``gt_points`` (P, 3) ``[t, east, north]``.

    Returns the observations (time-keyed) and the rank of the right place in each (-1 absent).
    """
    gt = np.asarray(gt_points, dtype=np.float64)
    obs_idx, _ = _split(len(gt), cfg)
    rng = np.random.default_rng(seed)
    places = np.unique(gt[:, 1:3], axis=0)
    lo = gt[:, 1:3].min(axis=0) - cfg.area_margin
    hi = gt[:, 1:3].max(axis=0) + cfg.area_margin
    out, ranks = [], []
    for j in obs_idx:
        c, r = simulate_candidates(rng, gt[j, 1:3], places, cfg, (lo, hi))
        out.append(Observation(c, t=float(gt[j, 0])))
        ranks.append(r)
    return out, np.asarray(ranks, dtype=np.int64)


@dataclass
class TrimmedPDR:
    """The steps of a PDR result after a start time, re-anchored at a start position."""

    step_t: np.ndarray
    length: np.ndarray
    heading: np.ndarray
    heading_var: np.ndarray
    xy: np.ndarray
    start_t: float


def trim_pdr(pdr: Any, start_t: float, start_xy: Sequence[float]) -> TrimmedPDR:
    """Keep the steps strictly after ``start_t`` and rebuild ``xy`` from ``start_xy``.

    ``xy`` is re-accumulated as ``start + cumsum(L [cos psi, sin psi])`` (the PDR convention), so
    pure dead reckoning from the known start is exactly the fusion's ``"none"`` mode.
    """
    t = np.asarray(pdr.step_t, dtype=np.float64)
    keep = t > start_t
    L = np.asarray(pdr.length, dtype=np.float64)[keep]
    h = np.asarray(pdr.heading, dtype=np.float64)[keep]
    hv = np.asarray(pdr.heading_var, dtype=np.float64)[keep]
    s = np.asarray(start_xy, dtype=np.float64).reshape(2)
    xy = np.vstack([s, s + np.cumsum(L[:, None] * np.c_[np.cos(h), np.sin(h)], axis=0)]) if len(L) else s[None]
    return TrimmedPDR(t[keep], L, h, hv, xy, float(start_t))


def _errors(res: FusionResult | TrimmedPDR, gt: np.ndarray, held: np.ndarray) -> np.ndarray:
    if isinstance(res, TrimmedPDR):
        t, xy = np.concatenate([[res.start_t], res.step_t]), res.xy
    else:
        t, xy = res.t, res.xy
    return position_errors(t, xy, gt[held, 0], gt[held, 1:3])


def run_semireal(pdr_by_name: Mapping[str, Any], gt_points: np.ndarray, sim: SimConfig, fusion: FusionConfig,
                 seeds: Sequence[int], fused_base: str = "MDR-PDR", keep_trajectories: bool = False,
                 compare_white: bool = True, ext_base: str = "MDR-PDR", extended: bool = True,
                 candidates: Any = None, ext_fusion: FusionConfig | None = None) -> dict[str, Any]:
    """Run the ablation over seeds.

    Parameters
    ----------
    pdr_by_name : ``{"PDR": result_without_mdr, "MDR-PDR": result_with_mdr}`` (PDRResult-like; any
        subset; every entry is scored as a no-vision baseline).
    gt_points : (P, 3) ``[t, east, north]``.
    sim : candidate simulation.
    fusion : fusion parameters. With ``fusion.filter`` "imm" / "ekf" (``fusion=default``) they are
        the extended filters' (``filter`` / ``smoother`` overridden per method) and the paper's rows
        use :func:`src.fusion.kalman.paper_config`; with ``filter="kf"`` (``fusion=paper``) the
        paper's rows use them and the extended rows ``ext_fusion``; with ``filter="pf"`` the PF row
        uses them and the other extended rows ``ext_fusion``. ``mode`` is overridden per paper method.
    ext_fusion : the extended rows' parameters when ``fusion`` is not an EKF (default:
        :func:`src.fusion.kalman.default_config`, ``fusion=default``; the CLI passes it with the run's fix std).
    seeds : random seeds of the candidate simulation.
    fused_base : which PDR result the paper's PDR-VPR methods fuse (the paper: MDR-PDR).
    keep_trajectories : also return the seed-0 trajectories (for plots).
    compare_white : with ``heading_error == "bias"`` in the paper's config also run top1 / GES with
        the paper's white-noise accumulation.
    ext_base : which PDR result the extended filters (EKF, PF, EKF + RTS) fuse (falls back to
        ``fused_base`` when absent).
    extended : run the extended filters.
    candidates : optional ``callable(gt_points, sim, seed) -> (observations, true_rank)`` replacing
        :func:`simulate_observations` (e.g. measured candidate lists).

    Returns
    -------
    dict with ``"methods"`` {name: {"p75_per_seed", "p75_mean", "p75_std", "p75_pooled",
    "pooled": summary, "errors": pooled errors}}, ``"held_out"`` indices, ``"obs_points"``,
    ``"rank1_correct_rate"``, ``"ges_accept_rate"`` ...
    """
    gt = np.asarray(gt_points, dtype=np.float64)
    if gt.ndim != 2 or gt.shape[1] != 3 or len(gt) < 2:
        raise ValueError(f"run_semireal: gt_points must be (P >= 2, 3) [t, east, north], got {gt.shape}")
    if fused_base not in pdr_by_name:
        raise ValueError(f"run_semireal: fused_base {fused_base!r} not among {list(pdr_by_name)}")
    obs_idx, held = _split(len(gt), sim)
    t0, start = float(gt[0, 0]), gt[0, 1:3]
    trimmed = {name: trim_pdr(r, t0, start) for name, r in pdr_by_name.items()}
    errs: dict[str, list[np.ndarray]] = {name: [] for name in trimmed}
    # the paper's rows take the composed filter when it is the paper's (fusion=paper); the extended rows take
    # it when it is an EKF (imm / ekf), else the defaults (fusion=default); the PF row a composed pf itself (_pf_row)
    paper = fusion if fusion.filter == "kf" else paper_config()
    ext = fusion if fusion.filter in ("imm", "ekf") else (ext_fusion or default_config())
    if ext_base not in trimmed:
        ext_base = fused_base
    fused = [(m, paper, over, fused_base) for m, over in _FUSED]
    if compare_white and paper.heading_error != "white":
        fused += [(m, paper, over, fused_base) for m, over in _FUSED_WHITE]
    if extended:
        for m, over in _EXTENDED:
            if m == "PDR-VPR (PF)":
                fused.append((m, *_pf_row(fusion, ext, over), ext_base))
            else:
                fused.append((m, ext, over, ext_base))
    # the two-track bank (filter=imm) runs on its base and the other PDR track
    other = {b: next((n for n in trimmed if n != b), None) for b in trimmed}
    errs.update({m: [] for m, *_ in fused})
    simulate = candidates or simulate_observations
    trajectories: dict[str, np.ndarray] = {}
    for name, tr in trimmed.items():
        e = _errors(tr, gt, held)
        errs[name] = [e] * len(seeds)
        trajectories[name] = tr.xy
    rank1, accepted_any, used_true = [], [], []
    cfgs = {m: dataclasses.replace(base_cfg, **over) for m, base_cfg, over, _ in fused}
    for si, seed in enumerate(seeds):
        obs, true_rank = simulate(gt, sim, int(seed))
        rank1.append(np.mean(true_rank == 0))
        for m, _, _, base in fused:
            alt = trimmed[other[base]] if cfgs[m].filter == "imm" and other[base] is not None else None
            res = fuse(trimmed[base], obs, cfgs[m], start_t=t0, alt=alt)
            errs[m].append(_errors(res, gt, held))
            if m == "PDR-VPR (GES)":
                applied = res.obs_step >= 0
                accepted_any.append(np.mean(res.used_rank[applied] >= 0) if applied.any() else 0.0)
                ok = res.used_rank >= 0
                used_true.append(np.mean(res.used_rank[ok] == true_rank[ok]) if ok.any() else float("nan"))
            if si == 0 and keep_trajectories:
                trajectories[m] = res.xy
    methods = {}
    for name, lst in errs.items():
        per_seed = np.array([percentile(e, 75.0) for e in lst])
        pooled = np.concatenate(lst)
        methods[name] = {"p75_per_seed": per_seed.tolist(), "p75_mean": float(per_seed.mean()),
                         "p75_std": float(per_seed.std(ddof=1)) if len(per_seed) > 1 else 0.0,
                         "p75_pooled": percentile(pooled, 75.0), "pooled": summarize(pooled),
                         "errors": pooled.tolist()}
    out: dict[str, Any] = {
        "p": sim.p, "seeds": [int(s) for s in seeds], "methods": methods,
        "obs_points": obs_idx.tolist(), "held_out": held.tolist(),
        "rank1_correct_rate": float(np.mean(rank1)),
        "ges_accept_rate": float(np.mean(accepted_any)),
        # NaN when GES used no fix in any seed (every per-seed rate NaN), without numpy's empty-slice warning
        "ges_used_right_place_rate": (float(np.nanmean(used_true)) if np.isfinite(used_true).any()
                                      else float("nan")),
        "num_steps": {k: int(len(v.length)) for k, v in trimmed.items()},
        "bases": {m: base for m, _, _, base in fused},
    }
    if keep_trajectories:
        out["trajectories"] = trajectories
    return out


def _pf_row(fusion: FusionConfig, ext: FusionConfig, over: Mapping[str, Any]) -> tuple[FusionConfig, dict]:
    """The particle filter row's ``(config, overrides)``: a composed pf itself, else ``ext`` with ``PF_OVERRIDES``.
    Its fix std is its own (the composed pf's, else ``PF_OVERRIDES``'s 1.5 m) unless ``fix_std=<m>`` set one
    (a :class:`src.localization.fix_noise.FixStd` with ``given``), whichever ``fusion=`` is composed."""
    from src.localization.fix_noise import FixStd

    base, over = (fusion, {"smoother": "none"}) if fusion.filter == "pf" else (ext, dict(over))
    std = base.obs_std
    if isinstance(std, FixStd) and std.given:
        over["obs_std"] = std                      # fix_std=<m>: as every extended row
    elif fusion.filter == "pf" and isinstance(std, FixStd) and std.composed is not None:
        over["obs_std"] = std.composed             # fix_std=auto: the pf's own, as composed
    return base, over


def sweep_p(pdr_by_name: Mapping[str, Any], gt_points: np.ndarray, sim: SimConfig, fusion: FusionConfig,
            seeds: Sequence[int], ps: Sequence[float], compare_white: bool = True,
            **kwargs: Any) -> dict[float, dict[str, Any]]:
    """:func:`run_semireal` for each rank-1 probability in ``ps`` (``kwargs`` passed through)."""
    return {float(p): run_semireal(pdr_by_name, gt_points, dataclasses.replace(sim, p=float(p)), fusion, seeds,
                                   compare_white=compare_white, **kwargs) for p in ps}


def markdown_table(results_by_p: Mapping[float, Mapping[str, Any]], oracle: bool = False) -> str:
    """Markdown table: rows = methods, columns = p; cells ``mean ± std`` of the per-seed 75th percentile.

    With ``oracle`` the column ``p = 1`` is headed "oracle" (the right place at rank 1 of every list).
    """
    ps = list(results_by_p)
    names = list(next(iter(results_by_p.values()))["methods"])
    nseeds = len(next(iter(results_by_p.values()))["seeds"])
    head = "| method | " + " | ".join("oracle" if oracle and p == 1.0 else f"p = {p:g}" for p in ps) + " |"
    sep = "|---|" + "---|" * len(ps)
    rows = [head, sep]
    for n in names:
        cells = []
        for p in ps:
            m = results_by_p[p]["methods"][n]
            cells.append(f"{m['p75_mean']:.2f} ± {m['p75_std']:.2f}")
        rows.append(f"| {n} | " + " | ".join(cells) + " |")
    rows.append("")
    rows.append(f"75th-percentile horizontal error (m) at held-out points, mean ± std over {nseeds} seeds.")
    return "\n".join(rows)


def run_recording(recording: str | Path, output: str | Path | None, fusion: FusionConfig, sim: SimConfig,
                  seeds: int | Sequence[int] = 20, ps: Sequence[float] = (0.3, 0.5, 0.7, 0.9),
                  pdr_overrides: Mapping[str, Any] | None = None, plots: bool = True,
                  compare_white: bool = True, oracle: bool = True, ext_base: str = "MDR-PDR",
                  ext_fusion: FusionConfig | None = None, reader: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """End-to-end semi-real ablation on a recording with ground-truth points.

    Loads the recording (``src.imu.loader.load_recording``, with the reader options ``reader``:
    ``allow_gaps``, ``max_gap_s``, ``units``, see :func:`src.imu.loader.reader_kwargs`), runs PDR with and without MDR
    (``src.pdr.pipeline.run_pdr``), runs :func:`run_semireal` at ``sim.p`` and the sweep over
    ``ps`` (plus the oracle column, ``p = 1``, with ``oracle``), and (if ``output`` is given) writes ``ablation.json``, ``error_cdf.png`` and
    ``trajectories.png`` there.

    Returns the JSON-able report (also containing the markdown table under ``"table"``).
    """
    from src.imu.loader import load_recording
    from src.localization.methods import note_both_tracks
    from src.pdr.pipeline import PDRConfig, run_pdr_pair
    from src.utils.errors import DataError

    note_both_tracks(pdr_overrides)   # use_mdr=false: both tracks run anyway (one line on stderr)
    rec = load_recording(recording, **dict(reader or {}))
    if rec.gt_points is None or len(rec.gt_points) < 3:
        raise DataError(recording, "no ground-truth points (need >= 3 for the semi-real ablation)")
    check_split(recording, len(rec.gt_points), sim)
    base = PDRConfig(**dict(pdr_overrides or {}))
    pdrs = run_pdr_pair(rec, base)
    seed_list = list(range(seeds)) if isinstance(seeds, int) else [int(s) for s in seeds]
    gt = np.asarray(rec.gt_points, dtype=np.float64)
    kw = dict(compare_white=compare_white, ext_base=ext_base, ext_fusion=ext_fusion)
    main = run_semireal(pdrs, gt, sim, fusion, seed_list, keep_trajectories=True, **kw)
    cols = sorted({float(p) for p in ps} | ({1.0} if oracle else set()))
    sweep = sweep_p(pdrs, gt, sim, fusion, seed_list, [p for p in cols if p != float(sim.p)], **kw)
    sweep[float(sim.p)] = {k: v for k, v in main.items() if k != "trajectories"}
    sweep = dict(sorted(sweep.items()))
    table = markdown_table(sweep, oracle=oracle)
    report: dict[str, Any] = {
        "recording": str(recording), "name": rec.name, "gt_points": len(gt),
        "fusion": dataclasses.asdict(fusion), "sim": dataclasses.asdict(sim),
        "main": {k: v for k, v in main.items() if k != "trajectories"},
        "sweep": {f"{p:g}": {"methods": {n: {kk: vv for kk, vv in m.items() if kk != "errors"}
                                         for n, m in r["methods"].items()},
                             "rank1_correct_rate": r["rank1_correct_rate"], "ges_accept_rate": r["ges_accept_rate"]}
                  for p, r in sweep.items()},
        "table": table,
        "pdr_distance_m": {k: float(np.sum(v.length)) for k, v in pdrs.items()},
        "pdr_steps": {k: int(len(v.length)) for k, v in pdrs.items()},
        "gt_steps": rec.gt_steps, "gt_distance_m": rec.gt_distance,
    }
    if output is not None:
        from src.localization.plots import plot_error_cdf, plot_trajectories
        from src.utils.io import atomic_write_json, output_set

        out = Path(output)
        # one set: the figures and the JSON naming them replace the previous run's together (a failed or
        # interrupted run keeps that set whole); a figure this run skips is removed (never an old one beside it)
        with output_set(stale=[out / n for n in OUTPUT_FILES]) as stage:
            if plots:
                errs = {n: np.asarray(m["errors"]) for n, m in main["methods"].items() if n in CDF_METHODS}
                plot_error_cdf(errs, stage(out / "error_cdf.png"),
                               title=f"Errors at held-out points (p = {sim.p:g}, {len(seed_list)} seeds pooled)",
                               pooled=len(seed_list) > 1)
                report["cdf_png"] = str(out / "error_cdf.png")
                plot_trajectories({n: xy for n, xy in main["trajectories"].items() if n in CDF_METHODS},
                                  stage(out / "trajectories.png"), gt_xy=gt[:, 1:3],
                                  observations_xy=gt[main["obs_points"], 1:3],
                                  title=f"{rec.name[:40]} (seed {seed_list[0]})")
                report["trajectory_png"] = str(out / "trajectories.png")
            report["json"] = str(out / "ablation.json")
            atomic_write_json(stage(out / "ablation.json"), report)
    return report


#: the files :func:`run_recording` writes into its output folder
OUTPUT_FILES = ("ablation.json", "error_cdf.png", "trajectories.png")
_LOG_SUFFIXES = (".txt", ".csv")
SUMMARY_METHODS = ("PDR", "MDR-PDR", "PDR-VPR (GES)", DEFAULT_METHOD, ONE_TRACK_METHOD, "PDR-VPR (PF)",
                   "PDR-VPR (EKF + RTS, offline)")


def find_recordings(folder: str | Path) -> list[Path]:
    """The IMU logs under ``folder`` (recursive): ``*.txt`` / ``*.csv``, plain or ``.xz`` / ``.gz`` / ``.bz2``.

    A log present both plain and compressed at the same path (``x.txt`` and ``x.txt.xz``) is taken once
    (the plain file); logs of the same name in different subfolders are all taken. Sorted by file name.
    Sub-folders reached through symbolic links are followed (paths keep the link's name), as image folders'
    are (:func:`src.data.folders.list_images`); a real folder reached twice (a link loop, two links to one
    folder) is read once: under its own path when it is also reached without a link, else under the first
    link in sorted order. A sub-folder that cannot be read is a :class:`DataError` naming it (never a log
    silently left out).
    """
    import os

    from src.imu.compressed import strip_compression_suffix
    from src.utils.errors import DataError

    def unreadable(exc: OSError) -> None:
        raise DataError(exc.filename, f"cannot read this folder ({exc.strerror or exc})")

    folder = Path(folder)
    plain_dirs: set[str] = set()   # folders reached without following a link: read under their own path
    for dirpath, _, _ in os.walk(folder, onerror=unreadable):
        plain_dirs.add(dirpath)
    plain_real = {os.path.realpath(d) for d in plain_dirs}
    seen: set[str] = set()
    candidates: list[Path] = []
    for dirpath, dirnames, filenames in os.walk(folder, followlinks=True, onerror=unreadable):
        real = os.path.realpath(dirpath)
        if real in seen or (dirpath not in plain_dirs and real in plain_real):
            dirnames[:] = []   # a loop, or a folder read (or to be read) under another path
            continue
        seen.add(real)
        dirnames.sort()
        candidates += [Path(dirpath) / f for f in filenames]
    found: dict[Path, Path] = {}
    for f in sorted(candidates):
        if not f.is_file():
            continue
        plain = Path(strip_compression_suffix(str(f)))
        if plain.suffix.lower() not in _LOG_SUFFIXES:
            continue
        if plain not in found or f == plain:
            found[plain] = f
    return [found[k] for k in sorted(found, key=lambda p: (p.name, str(p)))]


def log_names(folder: str | Path, files: Sequence[str | Path]) -> list[str]:
    """A name per log of :func:`find_recordings`, unique in ``folder``: the file name without its compression
    and log suffix (``Trial01.txt.xz`` -> ``Trial01``, ``trial.rep01.txt`` -> ``trial.rep01``), or, where two logs
    share it (``x.txt`` / ``x.csv``, ``phoneA/walk.txt`` / ``phoneB/walk.txt``), the path relative to ``folder``
    without the compression suffix (``x.txt``, ``phoneA/walk.txt``). Used as table rows and output subfolders."""
    from collections import Counter

    from src.imu.compressed import strip_compression_suffix
    from src.utils.errors import DataError

    plain = [Path(strip_compression_suffix(str(f))) for f in files]
    stems = Counter(p.stem for p in plain)
    names = [p.stem if stems[p.stem] == 1 else p.relative_to(folder).as_posix() for p in plain]
    twice = [n for n, c in Counter(names).items() if c > 1]
    if twice:
        raise DataError(folder, f"two logs would both be named {twice[0]!r} (rename one)")
    return names


def run_folder(folder: str | Path, output: str | Path | None, fusion: FusionConfig, sim: SimConfig,
               seeds: int | Sequence[int] = 20, ps: Sequence[float] = (0.3, 0.5, 0.7, 0.9),
               pdr_overrides: Mapping[str, Any] | None = None, compare_white: bool = True, oracle: bool = True,
               ext_base: str = "MDR-PDR", ext_fusion: FusionConfig | None = None,
               reader: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """:func:`run_recording` on every log of a folder (each read with the reader options ``reader``), and the
    table of means over the logs.

    Returns ``{"logs": {name: {p: {method: p75 mean over seeds}}}, "mean": {p: {method: mean over
    logs}}, "table", "per_log_table", "checks"}`` and writes ``ablation_all.json`` (plus each log's
    ``<name>/ablation.json``, ``name`` from :func:`log_names`) to ``output``: only once every log has run, and
    as one set (:func:`_write_folder`), so a run that fails on some log leaves the previous run's files whole.
    """
    from src.localization.methods import note_both_tracks
    from src.utils.errors import DataError

    files = find_recordings(folder)
    if not files:
        raise DataError(folder, "no IMU logs (*.txt / *.csv, plain or compressed) in this folder")
    if note_both_tracks(pdr_overrides):   # once for the folder; run_pdr_pair sets use_mdr per track anyway
        pdr_overrides = {k: v for k, v in pdr_overrides.items() if k != "use_mdr"}
    logs: dict[str, dict[str, dict[str, float]]] = {}
    reports: dict[str, dict[str, Any]] = {}   # every log's report, written only once all logs have run
    for f, name in zip(files, log_names(folder, files)):
        rep = run_recording(f, None, fusion, sim,
                            seeds=seeds, ps=ps, pdr_overrides=pdr_overrides, plots=False, compare_white=compare_white,
                            oracle=oracle, ext_base=ext_base, ext_fusion=ext_fusion, reader=reader)
        reports[name] = rep
        logs[name] = {p: {m: v["p75_mean"] for m, v in r["methods"].items()} for p, r in rep["sweep"].items()}
    cols = list(next(iter(logs.values())))
    methods = list(next(iter(logs.values()))[cols[0]])
    mean = {p: {m: float(np.mean([logs[n][p][m] for n in logs])) for m in methods} for p in cols}
    head = "| method | " + " | ".join("oracle" if oracle and p == "1" else f"p = {p}" for p in cols) + " |"
    rows = [head, "|---|" + "---|" * len(cols)]
    rows += [f"| {m} | " + " | ".join(f"{mean[p][m]:.2f}" for p in cols) + " |" for m in methods]
    nseeds = seeds if isinstance(seeds, int) else len(seeds)
    rows += ["", f"75th-percentile error (m): mean over {nseeds} seeds, then over the {len(logs)} logs."]
    main_p = f"{float(sim.p):g}"
    shown = [m for m in SUMMARY_METHODS if m in methods]
    per = [f"| log (p = {main_p}) | " + " | ".join(shown) + " |", "|---|" + "---:|" * len(shown)]
    per += [f"| {n} | " + " | ".join(f"{logs[n][main_p][m]:.2f}" for m in shown) + " |" for n in logs]
    checks = _checks(logs, mean, cols, main_p)
    report = {"folder": str(folder), "files": [str(f) for f in files], "seeds": nseeds, "logs": logs, "mean": mean,
              "table": "\n".join(rows), "per_log_table": "\n".join(per), "checks": checks,
              "fusion": dataclasses.asdict(fusion), "sim": dataclasses.asdict(sim), "ext_base": ext_base}
    if output is not None:
        _write_folder(Path(output), reports, report)
    return report


def _write_folder(out: Path, reports: Mapping[str, dict[str, Any]], report: dict[str, Any]) -> None:
    """The outputs of :func:`run_folder`, replaced as one set (:func:`src.utils.io.output_set`): every log's
    ``<name>/ablation.json`` (as :func:`run_recording` writes it without figures: a figure an earlier run left
    there is removed) and ``ablation_all.json``. Called only once every log has run, so a run that fails on a
    log leaves the previous run's files as they were, and the renames are done together at the end."""
    from src.utils.io import atomic_write_json, output_set

    with output_set(stale=[out / name / n for name in reports for n in OUTPUT_FILES]) as stage:
        for name, rep in reports.items():
            rep["json"] = str(out / name / "ablation.json")
            atomic_write_json(stage(out / name / "ablation.json"), rep)
        report["json"] = str(out / "ablation_all.json")
        atomic_write_json(stage(out / "ablation_all.json"), report)


def _checks(logs: Mapping[str, Any], mean: Mapping[str, Any], cols: Sequence[str], main_p: str) -> list[str]:
    """One line per property of issue 11 (the default fusion against the better pure PDR)."""
    d = DEFAULT_METHOD
    pure = min(("PDR", "MDR-PDR"), key=lambda m: mean[main_p][m])
    best = mean[main_p][pure]
    out = [f"{d} at p = {main_p}: {mean[main_p][d]:.2f} m = {mean[main_p][d] / best:.2f} x the better pure PDR "
           f"({pure}, {best:.2f} m)"]
    probs = [p for p in cols if p != "1"]
    seq = [mean[p][d] for p in probs]
    mono = all(b <= a + 1e-12 for a, b in zip(seq, seq[1:]))
    out.append(f"{d} over p = {', '.join(probs)}: {', '.join(f'{v:.2f}' for v in seq)} "
               f"({'monotone' if mono else 'NOT monotone'}); lowest p {'<=' if seq[0] <= best else '>'} {pure}")
    for p in probs:
        if float(p) >= 0.5:
            worse = [f"{n} ({logs[n][p][d]:.2f} > {logs[n][p][pure]:.2f})" for n in logs if logs[n][p][d] > logs[n][p][pure]]
            out.append(f"p = {p}: {d} worse than {pure} on {len(worse)} of {len(logs)} logs" +
                       (": " + ", ".join(worse) if worse else ""))
            # the strict reading: against the better of the two pure PDRs on each log
            strict = [f"{n} ({logs[n][p][d]:.2f} > {min(logs[n][p]['PDR'], logs[n][p]['MDR-PDR']):.2f})" for n in logs
                      if "PDR" in logs[n][p] and logs[n][p][d] > min(logs[n][p]["PDR"], logs[n][p]["MDR-PDR"])]
            if all("PDR" in logs[n][p] for n in logs):
                out.append(f"p = {p}: {d} worse than the better pure PDR of each log on {len(strict)} of {len(logs)} logs"
                           + (": " + ", ".join(strict) if strict else ""))
    for n in logs:  # issue 11: Trial27 within 2 x its PDR-without-MDR error at the main p
        if "Trial27" in n and "PDR" in logs[n][main_p]:
            r = logs[n][main_p][d] / logs[n][main_p]["PDR"]
            out.append(f"{n} at p = {main_p}: {d} {logs[n][main_p][d]:.2f} m = {r:.2f} x PDR without MDR "
                       f"({logs[n][main_p]['PDR']:.2f} m)")
    return out
