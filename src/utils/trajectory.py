"""Trajectory errors: a trajectory interpolated at timestamps, horizontal errors at ground-truth points.

Positions are metres in a local east/north frame. Shared by the PDR evaluation (src.pdr) and the
localisation metrics (src.localization.metrics), so there is one definition of "the error at a point".
"""
from __future__ import annotations

import numpy as np

__all__ = ["interpolate_trajectory", "position_errors"]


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
