"""Weinberg step length ``L = K (a_max - a_min)^(1/4)`` and the calibration of K.

``a`` is the vertical specific force smoothed by the step detector's sliding mean (m/s^2); the
range is taken between consecutive valid peaks (see :mod:`src.pdr.kernel`). K depends on the
person (leg length, gait) and a little on the phone placement, so it is calibrated per user from a
walk of known length; since L is linear in K and the steps do not depend on K, the least-squares
calibration has the closed form ``K = D / sum_i d_i^(1/4)``.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.pipeline import PDRResult, run_pdr
from src.utils.errors import DataError

__all__ = ["weinberg_length", "calibrate_weinberg_k", "calibrate_weinberg_k_segments"]


def weinberg_length(a_range: np.ndarray | float, k: float) -> np.ndarray:
    """``K * a_range ** 0.25`` (``a_range`` = a_max - a_min in m/s^2, clipped at 0)."""
    return k * np.power(np.maximum(np.asarray(a_range, dtype=np.float64), 0.0), 0.25)


def calibrate_weinberg_k(rec: Recording, known_distance: float, cfg: PDRConfig | None = None,
                         t0: float | None = None, t1: float | None = None) -> float:
    """K such that the steps taken between ``t0`` and ``t1`` add up to ``known_distance`` metres.

    Parameters
    ----------
    rec : Recording
        A walk of known length.
    known_distance : float
        Walked distance (m) over [t0, t1].
    cfg : PDRConfig, optional
        Detector parameters (K itself is irrelevant).
    t0, t1 : float, optional
        Time interval; default the whole recording (or, when ``rec`` has ground-truth points,
        from the first to the last point).
    """
    if not known_distance > 0:
        raise ValueError(f"known_distance must be > 0, got {known_distance}")
    cfg = replace(cfg or PDRConfig(), start="recording")
    if cfg.heading_mode == "gt_segment":
        cfg = replace(cfg, heading_mode="auto")
    res = run_pdr(rec, cfg)
    if rec.gt_points is not None and len(rec.gt_points) >= 2:
        t0 = rec.gt_points[0, 0] if t0 is None else t0
        t1 = rec.gt_points[-1, 0] if t1 is None else t1
    t0 = -np.inf if t0 is None else t0
    t1 = np.inf if t1 is None else t1
    sel = (res.step_t > t0) & (res.step_t <= t1)
    s = float(np.sum(np.power(res.weinberg_range[sel], 0.25)))
    if s <= 0:
        raise DataError(rec.source or rec.name, "no steps detected in the calibration interval")
    return float(known_distance) / s


def calibrate_weinberg_k_segments(res: PDRResult, gt_points: np.ndarray, min_segment_m: float = 1.0) -> float:
    """K from surveyed points, using only segments between distinct points.

    Segments shorter than ``min_segment_m`` (the walker stayed at, or came back to, the same
    surveyed point -- e.g. a turnaround) are excluded together with their steps, because the
    distance walked there is unknown. ``K = sum(segment lengths) / sum(d_i^(1/4))`` over the
    steps inside the kept segments.
    """
    gt = np.asarray(gt_points, dtype=np.float64)
    num = 0.0
    den = 0.0
    for i in range(len(gt) - 1):
        d = float(np.hypot(*(gt[i + 1, 1:3] - gt[i, 1:3])))
        if d < min_segment_m:
            continue
        sel = (res.step_t > gt[i, 0]) & (res.step_t <= gt[i + 1, 0])
        num += d
        den += float(np.sum(np.power(res.weinberg_range[sel], 0.25)))
    if den <= 0:
        raise ValueError("no steps inside the ground-truth segments")
    return num / den
