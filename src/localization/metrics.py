"""Localisation error metrics: errors at timestamps, percentiles and empirical CDFs.

The competition metric (IPIN) is the 75th percentile of the horizontal error at the evaluation
points; positions are metres in a local east/north frame.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["interpolate_trajectory", "position_errors", "percentile", "empirical_cdf", "cdf_at",
           "summarize"]


def interpolate_trajectory(t_traj: np.ndarray, xy: np.ndarray, t_query: np.ndarray | float) -> np.ndarray:
    """Linearly interpolate a trajectory at query times.

    Parameters
    ----------
    t_traj : (S,) non-decreasing times of the trajectory positions (s).
    xy : (S, 2) positions.
    t_query : (Q,) query times. Times outside ``[t_traj[0], t_traj[-1]]`` get the first / last
        position (no extrapolation).

    Returns
    -------
    (Q, 2) positions (or (2,) for a scalar query).
    """
    t_traj = np.asarray(t_traj, dtype=np.float64).ravel()
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) != len(t_traj) or len(t_traj) == 0:
        raise ValueError(f"interpolate_trajectory: t_traj {t_traj.shape} and xy {xy.shape} must be (S,) and (S, 2)")
    if np.any(np.diff(t_traj) < 0) or not np.all(np.isfinite(t_traj)):
        raise ValueError("interpolate_trajectory: trajectory times must be finite and non-decreasing")
    tq = np.asarray(t_query, dtype=np.float64)
    out = np.stack([np.interp(tq.ravel(), t_traj, xy[:, 0]), np.interp(tq.ravel(), t_traj, xy[:, 1])], axis=-1)
    return out[0] if tq.ndim == 0 else out


def position_errors(t_traj: np.ndarray, xy: np.ndarray, gt_t: np.ndarray, gt_xy: np.ndarray) -> np.ndarray:
    """Horizontal errors (m) of a trajectory at ground-truth points ``(gt_t (P,), gt_xy (P, 2))``."""
    gt_xy = np.asarray(gt_xy, dtype=np.float64).reshape(-1, 2)
    gt_t = np.asarray(gt_t, dtype=np.float64).ravel()
    if len(gt_t) != len(gt_xy):
        raise ValueError(f"position_errors: {len(gt_t)} ground-truth times but {len(gt_xy)} positions")
    est = interpolate_trajectory(t_traj, xy, gt_t).reshape(-1, 2)
    return np.linalg.norm(est - gt_xy, axis=1)


def percentile(errors: Sequence[float] | np.ndarray, q: float = 75.0) -> float:
    """``q``-th percentile with linear interpolation between order statistics (numpy default).

    For sorted errors ``e_0 <= ... <= e_{n-1}`` the value is at fractional index ``q/100 (n-1)``.
    """
    e = np.asarray(errors, dtype=np.float64).ravel()
    if len(e) == 0:
        raise ValueError("percentile: no errors given")
    return float(np.percentile(e, q))


def empirical_cdf(errors: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Empirical CDF: sorted errors ``x`` and ``F(x_i) = (i + 1) / n`` (fraction of errors <= x_i)."""
    e = np.sort(np.asarray(errors, dtype=np.float64).ravel())
    if len(e) == 0:
        raise ValueError("empirical_cdf: no errors given")
    return e, np.arange(1, len(e) + 1, dtype=np.float64) / len(e)


def cdf_at(errors: Sequence[float] | np.ndarray, x: float | np.ndarray) -> float | np.ndarray:
    """Fraction of errors ``<= x``."""
    e = np.sort(np.asarray(errors, dtype=np.float64).ravel())
    if len(e) == 0:
        raise ValueError("cdf_at: no errors given")
    r = np.searchsorted(e, np.asarray(x, dtype=np.float64), side="right") / len(e)
    return float(r) if np.ndim(r) == 0 else r


def summarize(errors: Sequence[float] | np.ndarray) -> dict[str, float]:
    """``{"n", "mean", "median", "p75", "rmse", "max"}`` of a set of errors (m)."""
    e = np.asarray(errors, dtype=np.float64).ravel()
    if len(e) == 0:
        raise ValueError("summarize: no errors given")
    return {"n": int(len(e)), "mean": float(e.mean()), "median": float(np.median(e)),
            "p75": percentile(e, 75.0), "rmse": float(np.sqrt(np.mean(e ** 2))), "max": float(e.max())}
