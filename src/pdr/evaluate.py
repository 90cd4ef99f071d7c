"""Ground-truth metrics for a PDR result: point errors, loop closure, step count and distance."""
from __future__ import annotations

from typing import Any

import numpy as np

from src.imu.recording import Recording
from src.pdr.pipeline import PDRResult
from src.utils.trajectory import position_errors

__all__ = ["point_errors", "evaluate_pdr", "started_at_first_point"]


def point_errors(res: PDRResult, gt_points: np.ndarray) -> np.ndarray:
    """Horizontal error (m) at the ground-truth points AFTER THE START, ``gt_points[1:]`` (rows
    ``[t, east, north]``): (P - 1,), empty for a single point, when the track starts at the first point.

    The first point is the start when the PDR starts there (``PDRConfig.start='auto'``/``'gt'``,
    :func:`started_at_first_point`): its error is 0 by construction and it is not scored (a track started
    elsewhere, ``start='recording'``, is scored at every point). This is the one definition of "the error at the
    ground-truth points" across the framework: the walk metric
    (:func:`src.localization.methods.error_stats`, its checkpoints) and the ILC baseline
    (``benchmarks/ilc_baseline.py``) score the same points. The PDR position at a point's time is
    interpolated linearly between step positions (:meth:`PDRResult.position_at`,
    :func:`src.utils.trajectory.position_errors`).
    """
    gt = np.asarray(gt_points, dtype=np.float64).reshape(-1, 3)
    if started_at_first_point(res, gt):
        gt = gt[1:]
    return position_errors(np.concatenate([[res.start_t], res.step_t]), res.xy, gt[:, 0], gt[:, 1:3])


def started_at_first_point(res: PDRResult, gt_points: np.ndarray) -> bool:
    """The track starts at the first ground-truth point (its time and position): ``PDRConfig.start``
    ``'auto'`` / ``'gt'`` with surveyed points. Only then is that point left out of the scoring; a track
    started elsewhere (``start='recording'``: the first sample, at the origin) is scored there too."""
    gt = np.asarray(gt_points, dtype=np.float64).reshape(-1, 3)
    if not len(gt) or res.xy is None or not len(res.xy):
        return False
    return bool(abs(float(res.start_t) - gt[0, 0]) <= 1e-6 and np.allclose(res.xy[0], gt[0, 1:3], rtol=0, atol=1e-6))


def evaluate_pdr(res: PDRResult, rec: Recording) -> dict[str, Any]:
    """All metrics the recording's ground truth allows.

    Returns a dict with ``steps``, ``distance_m`` and, where available: ``gt_steps``,
    ``step_count_error`` (signed), ``step_count_error_pct``; ``gt_distance_m``,
    ``distance_error_pct`` (signed, vs the walked distance; for surveyed points the PDR distance
    between the first and the last point's times); ``loop_closure_m`` and
    ``loop_closure_pct`` (closed loops: |end - start| / PDR distance); ``point_errors_m``
    (per point after the start: :func:`point_errors`, the first point is never scored), and their
    ``mean_error_m``, ``p75_error_m``, ``max_error_m`` (these four only with at least 2 points).
    """
    out: dict[str, Any] = {"steps": res.n_steps, "distance_m": res.distance}
    if rec.gt_steps is not None:
        err = res.n_steps - int(rec.gt_steps)
        out.update(gt_steps=int(rec.gt_steps), step_count_error=err,
                   step_count_error_pct=100.0 * err / max(1, int(rec.gt_steps)))
    if rec.gt_points is not None and len(rec.gt_points):
        gt = rec.gt_points
        e = point_errors(res, gt)  # the points after the start
        if e.size:
            out.update(point_errors_m=e.tolist(), mean_error_m=float(np.mean(e)),
                       p75_error_m=float(np.percentile(e, 75)), max_error_m=float(np.max(e)))
        sel = (res.step_t > gt[0, 0]) & (res.step_t <= gt[-1, 0])
        d_pdr = float(np.sum(res.length[sel]))
        out["distance_between_gt_m"] = d_pdr
        if rec.gt_distance:
            out.update(gt_distance_m=float(rec.gt_distance),
                       distance_error_pct=100.0 * (d_pdr - rec.gt_distance) / rec.gt_distance)
    elif rec.gt_distance:
        out.update(gt_distance_m=float(rec.gt_distance),
                   distance_error_pct=100.0 * (res.distance - rec.gt_distance) / rec.gt_distance)
    if rec.gt_closed_loop:
        lc = float(np.hypot(*(res.xy[-1] - res.xy[0])))
        out.update(loop_closure_m=lc, loop_closure_pct=100.0 * lc / max(res.distance, 1e-9))
    return out
