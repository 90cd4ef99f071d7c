"""Leave-one-ROUTE-out cross-validation of the PDR parameters.

    python -m src.pdr.crossval [folder=../shared/data/imu/ipin2023/more] [grid=mdr] [out=cv.json]
    python -m src.pdr.crossval nested=true   # nested: MDR-PDR vs PDR without MDR, selected the same way

(the tables: :mod:`src.pdr.crossval.report`; the entry point: ``__main__``, conf/crossval.yaml)

Several IPIN 2023 logs walk the same route twice (``..._TrainingTrial27_repetition01`` and
``..._repetition02``): two repetitions of one route are nearly the same walk, so tuning on one and
scoring on the other would leak. The unit of the split is therefore the *route*, parsed from the
file name (:func:`route_of`: ``TrialNN`` for IPIN; ``<site>_<floor>`` for ILC 2.0 path files, whose
walks on one floor may share corridors; otherwise the name less a ``_repetitionNN`` / ``-repNN`` suffix)
and compared case-insensitively (:func:`route_key`); every repetition of the left-out route is scored with the
parameters chosen on the other routes (:func:`loro_splits`).

Selection rule: the candidate (a set of :class:`PDRConfig` overrides from :data:`GRIDS`) with the
lowest mean 75th-percentile error at the ground-truth points over the training logs, ties broken
by the order of the grid. The score is the competition metric: p75 of the horizontal error at the
POSI points, absolute heading (magnetometer + declination), start at the first POSI point, no
ground truth used after it.

``nested=true`` (:func:`nested_crossvalidate`) is the honest figure: for each left-out route the
strategy (``mdr_mode``: kf, band, paper, qsf, xio, magdip; for the no-MDR baseline the Madgwick
MARG or the offset filter) is chosen by an inner leave-one-route-out on the other routes only,
then its parameters on those routes, from grids fixed before the run (``nested_mdr``: every MDR
candidate ever run on these logs, 59; ``nested_nomdr``: 12). On the fifteen logs of
``ipin2023/more/``, scored at the points after the start (session 22; the figures of sessions 13-21
below scored the start point too, whose error is 0): MDR-PDR 4.45 m, PDR without MDR 3.90 m (every fold:
Madgwick MARG, beta 0.05, gyro bias learned), phone 4.66 m; ``nested_mdr_smooth`` 3.49 m, ``nested_mdr_blend``
3.27 m (0.84x), ``nested_mdr_hde`` 2.06 m against 2.44 m (0.85x; worst log +0.21 m), ``nested_mdr_blend_hde``
2.23 m (0.92x). Session 21's figures (start point scored): MDR-PDR 6.31 m, PDR without MDR 3.83 m, phone 4.58 m. The single-level figures below are optimistic (their grids were
drawn up after looking at the same logs): ``grid=mdr`` 3.32 m, ``grid=mdr_wide`` 3.79 m; the
fixed 59-point grid, single-level: 3.79 m. With the offline RTS smoother of the offset filter
(``grid=nested_mdr_smooth``: the same 59 plus 12 smoothed Kalman points, fixed before its first
run): MDR-PDR 3.40 m against 3.83 m, every fold kf + smoother (``pdr=kf_smooth``, batch only).
With the two-track blend of :mod:`src.pdr.blend` (``grid=nested_mdr_blend``: + 36 blend points,
fixed before its first run): 3.20 m (0.84x; worst log T02 repetition 1, +1.25 m), seven folds the
blend at weight 0.25 (``pdr=kf_blend``); its variance-weighted variant (``grid=nested_mdr_blend_var``):
3.25 m. With heuristic drift elimination on both sides (every candidate with and without
:data:`HDE_POINTS`, against ``nested_nomdr_hde``; the building axis from conf/crossval.yaml ``hde_axis``):
``grid=nested_mdr_hde`` (causal) 2.00 m against 2.40 m (0.83x; worst log +0.22 m), ``pdr=kf_hde``;
``grid=nested_mdr_blend_hde`` 2.20 m (0.92x; worst +0.78 m), ``pdr=kf_blend_hde``. The nested table also
scores each fold's MDR choice with ``use_mdr=False`` (the paper's ablation, the MDR alone:
:func:`src.pdr.crossval.report.same_filter_without_mdr`): 2.11 m with HDE (0.95x), 4.08 m for the blend
grid (0.78x, worst log +1.78 m).

:func:`choose_nested_on_all` runs the nested procedure's choice on ALL the given logs: that is how
the MDR defaults in ``conf/pdr/default.yaml`` are chosen (``kf``, 10 deg/uT, q 0.3, gyro bias
learned; the adaptive variance ``mdr_kf_adapt_tau_s`` is not chosen); the other recordings are
held out entirely. :func:`choose_on_all` is the single-level rule (``grid=steps``: Weinberg K and
beta with the MDR defaults; chose the shipped K = 0.45 and beta = 0.05). The step *detector* thresholds are documented in
:class:`src.pdr.config.PDRConfig` (chosen on the Oxford counts and the IPIN step regularity).
"""
from __future__ import annotations

import re
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.evaluate import evaluate_pdr
from src.pdr.phone import run_phone_pdr
from src.pdr.pipeline import run_pdr
from src.utils.errors import DataError

__all__ = ["route_of", "route_key", "route_labels", "require_routes", "loro_splits", "nested_splits", "GRIDS",
           "families_of", "score_matrix", "require_ground_truth", "crossvalidate", "nested_crossvalidate",
           "choose_nested_on_all", "choose_on_all", "CVResult", "NestedResult", "IPIN_DECLINATION_DEG"]

#: Magnetic declination at the IPIN 2023 venue (Nuremberg, 49.461 N 11.111 E, June 2023), degrees east: WMM2020
#: gives +4.01, IGRF-13 +3.92. Until session 23 this was +3.5, attributed to the WMM by mistake.
IPIN_DECLINATION_DEG = 4.0

_TRIAL = re.compile(r"Trial(\d+)", re.IGNORECASE)
#: ILC 2.0 path files: ``<site>_<floor>_<path id>``; the floor is any token (``F4``, ``1F``, ``LG1``, ``B1``).
_ILC = re.compile(r"^site(\d+)_([A-Za-z0-9]+)_", re.IGNORECASE)
#: A repetition suffix of the fallback (``walkA_repetition02``, ``loop-rep2``, ``loop.rep_03``).
_REPETITION = re.compile(r"[_\-. ]*(?:repetition|rep)[_\-]?\d+$", re.IGNORECASE)


def route_of(name: str) -> str:
    """Route id of a recording name, for display: ``"T27"`` for ``IPIN2023_T3_TrainingTrial27_repetition02``,
    ``"site2_F4"`` for ``site2_F4_5dd3b10f44333f00067aa751`` (any floor token: ``site5_1F``, ``site5_LG1``;
    the site lower-case, the floor upper-case, whatever the name's casing), else the name without its
    extensions and without a repetition suffix (``walkA_repetition02`` -> ``walkA``).

    Two names are the same route when their :func:`route_key` (the lower-case id) is equal; the
    splits group by that key, so ``SITE2_F4_...`` and ``site2_f4_...`` are never on both sides."""
    base = Path(name).name
    m = _TRIAL.search(base)
    if m:
        return f"T{int(m.group(1)):02d}"
    m = _ILC.match(base)
    if m:
        return f"site{int(m.group(1))}_{m.group(2).upper()}"
    stem = base.split(".")[0]
    return _REPETITION.sub("", stem) or stem


def route_key(name: str) -> str:
    """Canonical route id of a recording name (the grouping key of the splits): :func:`route_of`
    lower-cased."""
    return route_of(name).lower()


def route_labels(names: Sequence[str]) -> list[str]:
    """Per name, the display id of its route: :func:`route_of` of the FIRST name with the same
    :func:`route_key`, so every name of one route carries one label."""
    first: dict[str, str] = {}
    return [first.setdefault(route_key(n), route_of(n)) for n in names]


def require_routes(names: Sequence[str], at_least: int, what: str, path: str | Path | None = None) -> None:
    """One-line :class:`DataError` unless ``names`` hold at least ``at_least`` routes (naming the routes found)."""
    labels = route_labels(names)
    found = list(dict.fromkeys(labels))
    if len(found) < at_least:
        listed = ", ".join(f"{r} ({labels.count(r)} file{'s' if labels.count(r) != 1 else ''})" for r in found)
        raise DataError(path, f"{what} needs at least {at_least} routes, found {len(found)}"
                              + (f": {listed}" if found else ""))


def loro_splits(names: Sequence[str]) -> list[tuple[str, list[int], list[int]]]:
    """``[(route, train indices, test indices)]``: one fold per route (:func:`route_key`), all its
    repetitions held out; ``route`` is its display id (:func:`route_labels`)."""
    routes = route_labels(names)
    out = []
    for r in dict.fromkeys(routes):
        test = [i for i, x in enumerate(routes) if x == r]
        train = [i for i, x in enumerate(routes) if x != r]
        out.append((r, train, test))
    return out


def nested_splits(names: Sequence[str]) -> list[tuple[str, list[int], list[int], list[tuple[str, list[int], list[int]]]]]:
    """``[(outer route, outer train, outer test, inner folds)]``: the outer level leaves one route
    out; the inner folds (``(route, train, test)`` as in :func:`loro_splits`, indices into the full
    list) leave one of the *remaining* routes out and never touch the outer test route."""
    out = []
    for r, train, test in loro_splits(names):
        inner = [(ri, [train[i] for i in tr], [train[i] for i in te])
                 for ri, tr, te in loro_splits([names[i] for i in train])]
        out.append((r, train, test, inner))
    return out


def _grid_mdr_wide() -> list[dict[str, Any]]:
    """The first grid (41 points): one candidate per strategy family (the older ones at their
    documented settings) plus the Kalman offset filter on 36 points. Its per-fold choice is
    unstable (the T02 and T03 folds pick neighbours of the winner that are 1-3 m worse on the
    left-out route): kept to report that, ``grid=mdr_wide``."""
    g: list[dict[str, Any]] = _grid_families()
    for q in (0.1, 0.3):
        for r0 in (5.0, 15.0):
            for cm in (0.0, 3.0, 10.0):
                for cq in (0.0, 1.0, 3.0):
                    g.append({"mdr_mode": "kf", "mdr_kf_drift_dps": q, "mdr_kf_mag_std_deg": r0,
                              "mdr_kf_deg_per_ut": cm, "mdr_kf_deg_per_dip_deg": 0.0, "mdr_kf_qsf_gain": cq,
                              "mdr_qsf_window_s": 0.5, "mdr_ref_tau_s": 0.0, "mdr_hold_s": 0.0,
                              "mdr_recover_s": 0.0, "mdr_kf_gate": 0.0, "mdr_kf_adapt_tau_s": 0.0})
    return g


def _grid_families() -> list[dict[str, Any]]:
    """The older strategy families at their documented settings."""
    return [
        {"mdr_mode": "band", "mdr_t_m": 5.0, "mdr_t_i_deg": 10.0, "mdr_hold_s": 2.0},
        {"mdr_mode": "paper", "mdr_t_m": 5.0, "mdr_t_i_deg": 10.0, "mdr_hold_s": 2.0},
        {"mdr_mode": "qsf", "mdr_qsf_deg": 5.0, "mdr_qsf_window_s": 0.5, "mdr_hold_s": 2.0, "mdr_recover_s": 10.0},
        {"mdr_mode": "xio", "mdr_xio_deg": 10.0, "mdr_hold_s": 2.0, "mdr_recover_s": 10.0},
        {"mdr_mode": "magdip", "mdr_t_m": 10.0, "mdr_t_i_deg": 10.0, "mdr_ref_tau_s": 10.0, "mdr_offset_tau_s": 5.0,
         "mdr_rate_tau_s": 30.0, "mdr_hold_s": 2.0, "mdr_recover_s": 10.0},
    ]


def _grid_mdr() -> list[dict[str, Any]]:
    """The strategy families plus the Kalman offset filter on 12 points (17 in all).

    Fewer free parameters than the wide grid, fixed on physical grounds rather than searched:
    the QSF term has gain 1 (a change of the field direction in the gyro frame by x deg *is* a
    heading error of the order of x deg: the natural unit), the base std is 5 deg (one sample's
    compass error from the measured noise and tilt error, see ``mag_heading_variance``). Searched:
    the gyro drift density q (0.1 / 0.3 / 1 deg/sqrt(s)), the magnitude term (3 deg/uT ~ the
    heading error of a perpendicular disturbance of 1 uT on the ~20 uT horizontal field, or 10)
    and the gyro-bias learning (off / 20 s). NOTE: this smaller grid was drawn up after the wide
    grid had been run on the same fifteen logs, so its leave-one-route-out figure is somewhat
    optimistic (the wide grid's, with gyro-bias learning on, is 3.79 m).
    """
    g = _grid_families()
    for tb in (0.0, 20.0):
        for q in (0.1, 0.3, 1.0):
            for cm in (3.0, 10.0):
                g.append({"mdr_mode": "kf", "gyro_bias_tau_s": tb, "mdr_kf_drift_dps": q, "mdr_kf_mag_std_deg": 5.0,
                          "mdr_kf_deg_per_ut": cm, "mdr_kf_deg_per_dip_deg": 0.0, "mdr_kf_qsf_gain": 1.0,
                          "mdr_qsf_window_s": 0.5, "mdr_ref_tau_s": 0.0, "mdr_hold_s": 0.0,
                          "mdr_recover_s": 0.0, "mdr_kf_gate": 0.0, "mdr_kf_adapt_tau_s": 0.0})
    return g


def _grid_steps() -> list[dict[str, Any]]:
    """Weinberg K and the attitude gain beta, one at a time around the shipped values."""
    return ([{"weinberg_k": k} for k in (0.40, 0.425, 0.45, 0.475, 0.50)]
            + [{"beta": b} for b in (0.02, 0.05, 0.1)])


def _grid_nomdr() -> list[dict[str, Any]]:
    """PDR without MDR, for the nested comparison: the Madgwick MARG filter (magnetometer always
    used) with beta 0.02 / 0.05 / 0.1, and the offset Kalman filter with every magnetometer sample
    at the base variance, drift density 0.1 / 0.3 / 1 deg/sqrt(s); each with and without gyro-bias
    learning (12 points)."""
    g: list[dict[str, Any]] = []
    for tb in (0.0, 20.0):
        for b in (0.02, 0.05, 0.1):
            g.append({"mdr_mode": "band", "use_mdr": False, "beta": b, "gyro_bias_tau_s": tb})
        for q in (0.1, 0.3, 1.0):
            g.append({"mdr_mode": "kf", "use_mdr": False, "mdr_kf_drift_dps": q, "mdr_kf_mag_std_deg": 5.0,
                      "gyro_bias_tau_s": tb})
    return g


def _grid_adapt() -> list[dict[str, Any]]:
    """The Kalman offset filter with the per-walk adaptive base variance (``mdr_kf_adapt_tau_s``
    10 / 60 s) and the magnitude term 0 / 3 / 10 deg per uT (6 points; drawn up before any run
    of the adaptive filter on the IPIN logs; on all fifteen, 60 s / 10 deg per uT gives 3.44 m
    against 3.32 m without it, so it is not chosen)."""
    return [{"mdr_mode": "kf", "mdr_kf_adapt_tau_s": ta, "mdr_kf_drift_dps": 0.3, "mdr_kf_mag_std_deg": 5.0,
             "mdr_kf_deg_per_ut": cm, "mdr_kf_deg_per_dip_deg": 0.0, "mdr_kf_qsf_gain": 1.0, "mdr_qsf_window_s": 0.5,
             "mdr_ref_tau_s": 0.0, "mdr_hold_s": 0.0, "mdr_recover_s": 0.0, "mdr_kf_gate": 0.0}
            for ta in (10.0, 60.0) for cm in (0.0, 3.0, 10.0)]


def _grid_nested_mdr() -> list[dict[str, Any]]:
    """Every MDR candidate ever run on these logs, fixed before the nested run: the wide grid (41),
    the compact grid's Kalman points (12) and the adaptive-variance points (6), duplicates removed."""
    g: list[dict[str, Any]] = []
    for ov in _grid_mdr_wide() + _grid_mdr() + _grid_adapt():
        if ov not in g:
            g.append(ov)
    return g


def _grid_nested_mdr_smooth() -> list[dict[str, Any]]:
    """``nested_mdr`` plus the offline RTS-smoothed Kalman offset filter (``mdr_kf_smooth``) on the
    compact grid's 12 Kalman points (gyro-bias learning off / 20 s, drift density 0.1 / 0.3 / 1
    deg/sqrt(s), magnitude term 3 / 10 deg per uT): 71 candidates. Drawn up, and committed, before
    any run of the smoother on the IPIN logs; the smoother is the same filter plus a backward pass,
    so its points belong to the ``kf`` family (like the adaptive variance)."""
    return [*_grid_nested_mdr(), *_smoothed_kf()]


def _smoothed_kf(**extra: Any) -> list[dict[str, Any]]:
    """The 12 Kalman points of ``grid=mdr`` with the RTS smoother (``mdr_kf_smooth``) and ``extra``."""
    return [{**ov, "mdr_kf_smooth": True, **extra} for ov in _grid_mdr() if ov.get("mdr_mode") == "kf"]


def _grid_nested_mdr_blend() -> list[dict[str, Any]]:
    """``nested_mdr_smooth`` plus the offline two-track blend (``mdr_blend_nomdr``, :mod:`src.pdr.blend`):
    the 12 smoothed Kalman points, each blended with the no-MDR Madgwick MARG heading at weight
    0.25 / 0.5 / 0.75 (36 points, family ``blend``): 107 candidates. Drawn up, and committed, before
    any run of the blend on the IPIN logs; the weights are the quartiles of [0, 1], not tuned."""
    return [*_grid_nested_mdr_smooth(), *(p for w in (0.25, 0.5, 0.75) for p in _smoothed_kf(mdr_blend_nomdr=w))]


def _grid_nested_mdr_blend_var() -> list[dict[str, Any]]:
    """``nested_mdr_blend`` plus the variance-weighted blend (``mdr_blend_std_deg``, :mod:`src.pdr.blend`):
    the 12 smoothed Kalman points with a no-MDR heading std of 0.25 / 0.5 / 1 deg (36 points, family
    ``blend_var``): 143 candidates. Drawn up, and committed, after the fixed-weight blend's nested run
    (grid ``nested_mdr_blend``) but before any run of the variance-weighted one; the stds were set
    from the smoother's posterior std alone (IMU only: 10-90 % range 0.2-0.4 / 0.3-0.8 / 0.6-1.7 deg at
    drift 0.1 / 0.3 / 1 deg/sqrt(s) on those logs), so that the weights span ~0.1-0.9."""
    return [*_grid_nested_mdr_blend(), *(p for sd in (0.25, 0.5, 1.0) for p in _smoothed_kf(mdr_blend_std_deg=sd))]


#: The heuristic drift elimination points added to every candidate of a grid (``*_hde`` grids):
#: gain 0.1 / 0.2 / 0.5 per straight step, gaps up to 10 / 15 / 20 deg closed, straight = the
#: previous 3 step headings within 10 deg; the axis is the run's ``hde_axis`` (conf/crossval.yaml).
HDE_POINTS: tuple[dict[str, Any], ...] = tuple(
    {"hde": True, "hde_gain": g, "hde_snap_deg": s, "hde_straight_deg": 10.0, "hde_window": 3}
    for g in (0.1, 0.2, 0.5) for s in (10.0, 15.0, 20.0))


def _with_hde(grid: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``grid`` followed by each of its candidates with each of :data:`HDE_POINTS` (families ``<filter>+hde``)."""
    return [*grid, *({**ov, **h} for ov in grid for h in HDE_POINTS)]


def _family(ov: dict[str, Any]) -> str:
    """Strategy family of a candidate; ``+hde`` when the drift elimination stage is on (see :func:`_filter_family`)."""
    return _filter_family(ov) + ("+hde" if ov.get("hde") else "")


def _filter_family(ov: dict[str, Any]) -> str:
    """Strategy family of a candidate (the unit the nested inner level selects): the heading filter
    itself -- ``mdr_mode`` (kf, band, paper, qsf, xio, magdip) with MDR; the Madgwick MARG filter or
    the offset filter without it. Never a subset of one filter's parameters: a partition drawn
    around parameter values would let whoever draws it choose the answer."""
    if ov.get("mdr_blend_std_deg", 0.0) and ov.get("use_mdr", True):
        return "blend_var"
    if ov.get("mdr_blend_nomdr", 0.0) and ov.get("use_mdr", True):
        return "blend"   # a different heading estimator: two filters combined (src.pdr.blend)
    if not ov.get("use_mdr", True):
        return "madgwick_no_mdr" if ov.get("mdr_mode") in ("band", "paper") else "kf_no_mdr"
    return str(ov.get("mdr_mode", "kf"))


#: Candidate override sets per grid name (``mdr``: the MDR strategies; ``steps``: K and beta;
#: ``nested_mdr`` / ``nested_nomdr``: the fixed grids of the nested cross-validation).
GRIDS: dict[str, list[dict[str, Any]]] = {"mdr": _grid_mdr(), "mdr_wide": _grid_mdr_wide(), "steps": _grid_steps(),
                                          "none": [{}], "nested_mdr": _grid_nested_mdr(),
                                          "nested_nomdr": _grid_nomdr(), "nested_mdr_smooth": _grid_nested_mdr_smooth(),
                                          "nested_mdr_blend": _grid_nested_mdr_blend(),
                                          "nested_mdr_blend_var": _grid_nested_mdr_blend_var(),
                                          "nested_mdr_hde": _with_hde(_grid_nested_mdr()),
                                          "nested_mdr_blend_hde": _with_hde(_grid_nested_mdr_blend()),
                                          "nested_nomdr_hde": _with_hde(_grid_nomdr())}


def families_of(candidates: Sequence[dict[str, Any]]) -> dict[str, list[int]]:
    """``{family: candidate indices}`` in grid order."""
    out: dict[str, list[int]] = {}
    for c, ov in enumerate(candidates):
        out.setdefault(_family(ov), []).append(c)
    return out



def require_ground_truth(recs: Sequence[Recording]) -> None:
    """One-line :class:`DataError` naming the first recording without ground-truth points after the start
    (nothing to score: :func:`src.pdr.evaluate.point_errors` never scores the first point)."""
    for r in recs:
        if r.gt_points is None or not len(r.gt_points):
            raise DataError(r.source or r.name, "no ground-truth points (POSI / waypoints): cannot be scored")
        if len(r.gt_points) < 2:
            raise DataError(r.source or r.name, "only 1 ground-truth point (POSI / waypoints), the start: "
                                                "no point after it to score")


def score_matrix(recs: Sequence[Recording], candidates: Sequence[dict[str, Any]], base: PDRConfig,
                 verbose: bool = False) -> np.ndarray:
    """``p75[c, i]``: 75th-percentile error of candidate ``c`` on recording ``i`` (m).

    Candidates that differ only in the heuristic drift elimination (``hde*`` keys, a stage after
    the heading filter: :mod:`src.pdr.hde`) share one filter run per recording; HDE is applied to
    its result (:func:`src.pdr.hde.drift_eliminated`, the same floats as ``run_pdr`` with HDE on).
    Every recording needs ground-truth points (:func:`require_ground_truth`)."""
    from src.pdr.hde import drift_eliminated

    require_ground_truth(recs)
    def filter_part(ov: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in ov.items() if not k.startswith("hde")}

    out = np.full((len(candidates), len(recs)), np.nan)
    groups: dict[tuple, list[int]] = {}
    for c, ov in enumerate(candidates):
        groups.setdefault(tuple(sorted((k, repr(v)) for k, v in filter_part(ov).items())), []).append(c)
    for cs in groups.values():
        filt = replace(base, **filter_part(candidates[cs[0]]), hde=False)
        cfgs = [replace(base, **candidates[c]) for c in cs]
        for i, r in enumerate(recs):
            res = run_pdr(r, filt)
            for c, cfg in zip(cs, cfgs):
                out[c, i] = evaluate_pdr(drift_eliminated(res, cfg) if cfg.hde else res, r)["p75_error_m"]
        if verbose:
            for c in cs:
                print(f"  candidate {c + 1}/{len(candidates)} {candidates[c]}: mean p75 {np.mean(out[c]):.2f} m",
                      file=sys.stderr)
    return out


@dataclass
class CVResult:
    """Per-log cross-validated scores and the candidate each fold chose."""

    names: list[str]
    routes: list[str]
    p75: np.ndarray                 # (n,) cross-validated p75 per log
    chosen: list[dict[str, Any]]    # (n,) overrides chosen on the other routes
    matrix: np.ndarray              # (n_candidates, n)

    @property
    def mean(self) -> float:
        return float(np.mean(self.p75))


def crossvalidate(matrix: np.ndarray, names: Sequence[str], candidates: Sequence[dict[str, Any]]) -> CVResult:
    """Leave-one-route-out selection on a precomputed :func:`score_matrix`.

    Needs at least two routes (one fold's training side would be empty): a one-line
    :class:`DataError` naming the routes found otherwise."""
    require_routes(names, 2, "leave-one-route-out cross-validation")
    p75 = np.full(len(names), np.nan)
    chosen: list[dict[str, Any]] = [{} for _ in names]
    for _, train, test in loro_splits(names):
        c = int(np.argmin(np.mean(matrix[:, train], axis=1)))
        for i in test:
            p75[i] = matrix[c, i]
            chosen[i] = dict(candidates[c])
    return CVResult(list(names), route_labels(names), p75, chosen, matrix)


@dataclass
class NestedResult:
    """Nested leave-one-route-out: per log the outer score and what its fold chose."""

    names: list[str]
    routes: list[str]
    p75: np.ndarray                  # (n,) outer score per log
    family: list[str]                # (n,) family chosen by the inner level for the log's fold
    chosen: list[dict[str, Any]]     # (n,) candidate chosen in that family on the outer training routes
    inner: dict[str, dict[str, float]]  # outer route -> {family: inner-LORO mean p75}

    @property
    def mean(self) -> float:
        return float(np.mean(self.p75))


def _argmin_within(matrix: np.ndarray, idx: Sequence[int], cols: Sequence[int], ref: np.ndarray | None = None,
                   max_worse: float | None = None) -> int:
    """Candidate of ``idx`` with the lowest mean over ``cols`` (ties: grid order).

    Constrained rule (``ref``: a reference score matrix over the same logs, e.g. PDR without MDR on
    its own grid; ``max_worse`` in m): the reference is ITS best candidate on ``cols``, and only the
    candidates no more than ``max_worse`` worse than it on every log of ``cols`` compete; when none
    is, the one whose worst excess is smallest (ties: lower mean). Uses ``cols`` only."""
    sub = matrix[np.asarray(idx)][:, np.asarray(cols)]
    means = np.mean(sub, axis=1)
    if ref is None or max_worse is None:
        return int(idx[int(np.argmin(means))])
    r = ref[int(np.argmin(np.mean(ref[:, np.asarray(cols)], axis=1))), np.asarray(cols)]
    worst = np.max(sub - r[None, :], axis=1)
    ok = worst <= max_worse
    if np.any(ok):
        return int(idx[int(np.argmin(np.where(ok, means, np.inf)))])
    return int(idx[int(np.lexsort((means, worst))[0])])


def nested_crossvalidate(matrix: np.ndarray, names: Sequence[str], candidates: Sequence[dict[str, Any]],
                         families: dict[str, list[int]] | None = None, ref: np.ndarray | None = None,
                         max_worse: float | None = None) -> NestedResult:
    """Nested leave-one-route-out on a precomputed :func:`score_matrix` over a FIXED grid.

    Outer level: each route in turn is the test route. Inner level, on the other routes only:
    every strategy family (``families``, default :func:`families_of`) is scored by its own
    leave-one-route-out (within the family, the candidate with the lowest mean p75 on the inner
    training routes is scored on the inner left-out route); the family with the lowest inner mean
    wins, its best candidate on all the outer training routes is scored on the outer test route.
    So neither the strategy nor its parameters ever see the route they are scored on. With ``ref``
    and ``max_worse`` every parameter choice (inner and outer) uses the constrained rule of
    :func:`_argmin_within` on its own training routes (``max_worse=1.0``: the issue's "no log more
    than 1 m worse than without MDR", demanded of the training routes); the family rule is unchanged.

    Needs at least three routes (with two, the inner level of each fold has no training route): a
    one-line :class:`DataError` naming the routes found otherwise.
    """
    require_routes(names, 3, "nested leave-one-route-out cross-validation")
    families = families or families_of(candidates)
    n = len(names)
    p75 = np.full(n, np.nan)
    fam_out: list[str] = [""] * n
    chosen: list[dict[str, Any]] = [{} for _ in range(n)]
    inner_scores: dict[str, dict[str, float]] = {}
    for route, train, test, inner in nested_splits(names):
        scores: dict[str, float] = {}
        for fam, idx in families.items():
            s = np.full(n, np.nan)
            for _, itrain, itest in inner:
                c = _argmin_within(matrix, idx, itrain, ref, max_worse)
                s[itest] = matrix[c, itest]
            scores[fam] = float(np.mean(s[train]))
        inner_scores[route] = scores
        best = min(scores, key=lambda f: (scores[f], list(families).index(f)))
        c = _argmin_within(matrix, families[best], train, ref, max_worse)
        for i in test:
            p75[i] = matrix[c, i]
            fam_out[i] = best
            chosen[i] = dict(candidates[c])
    return NestedResult(list(names), route_labels(names), p75, fam_out, chosen, inner_scores)


def choose_nested_on_all(matrix: np.ndarray, names: Sequence[str], candidates: Sequence[dict[str, Any]],
                         families: dict[str, list[int]] | None = None, ref: np.ndarray | None = None,
                         max_worse: float | None = None) -> tuple[str, dict[str, Any]]:
    """``(family, candidate)`` that the nested procedure's inner level picks when ALL the logs are
    its training routes (the family with the lowest leave-one-route-out mean, then its best
    candidate on all logs): how the shipped default is chosen. Needs at least two routes."""
    require_routes(names, 2, "the nested procedure's choice (a leave-one-route-out on all logs)")
    families = families or families_of(candidates)
    n = len(names)
    scores = {}
    for fam, idx in families.items():
        s = np.full(n, np.nan)
        for _, train, test in loro_splits(names):
            s[test] = matrix[_argmin_within(matrix, idx, train, ref, max_worse), test]
        scores[fam] = float(np.mean(s))
    best = min(scores, key=lambda f: (scores[f], list(families).index(f)))
    return best, dict(candidates[_argmin_within(matrix, families[best], list(range(n)), ref, max_worse)])


def choose_on_all(matrix: np.ndarray, candidates: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The candidate the same rule picks on all logs (how the shipped defaults were chosen)."""
    return dict(candidates[int(np.argmin(np.mean(matrix, axis=1)))])


def _load_folder(folder: Path) -> list[Recording]:
    from src.pdr.folder import recordings_in

    return [rec for _, rec in recordings_in(folder)]
