"""The error CDF that the tables' percentile inverts, for figures (:mod:`src.localization.plots`,
:mod:`src.pdr.folder`): a lower layer than both, so that the inertial side draws the same curve."""
from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["percentile_cdf"]


def percentile_cdf(errors: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The CDF that :func:`src.localization.metrics.percentile` inverts, as points of a piecewise-linear
    curve (draw with ``plot``).

    Sorted errors ``x_i`` with ``F_i = i / (n - 1)``: joined by straight lines, the curve meets ``F = q/100`` at
    exactly ``percentile(errors, q)`` (numpy's linear interpolation between order statistics), so a figure that
    marks p75 with a line at 0.75 and quotes that percentile in its legend agrees with itself and with the
    tables. (The step CDF ``(i + 1) / n`` of :func:`src.localization.metrics.empirical_cdf` reaches ``q`` only at
    ``x[ceil(q n) - 1]``, which with few points is visibly to the right of the interpolated percentile.) It is 0
    at the smallest error and 1 at the largest; one error gives a vertical segment ``(x_0, 0) -> (x_0, 1)``.
    Ties give vertical segments too. Non-finite errors are an error, as for the percentile.
    """
    e = np.sort(np.asarray(errors, dtype=np.float64).ravel())
    if len(e) == 0:
        raise ValueError("percentile_cdf: no errors given")
    if not np.all(np.isfinite(e)):
        raise ValueError(f"percentile_cdf: {int(np.sum(~np.isfinite(e)))} non-finite errors")
    if len(e) == 1:
        return np.repeat(e, 2), np.array([0.0, 1.0])
    return e, np.arange(len(e), dtype=np.float64) / (len(e) - 1)
