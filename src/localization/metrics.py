"""Localisation error metrics: percentiles and empirical CDFs (errors at timestamps: src.utils.trajectory).

The competition metric (IPIN) is the 75th percentile of the horizontal error at the evaluation
points; positions are metres in a local east/north frame.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from src.utils.cdf import percentile_cdf  # re-exported: the figures' CDF (src.pdr draws it too)

__all__ = ["percentile", "empirical_cdf", "percentile_cdf", "cdf_at", "summarize"]


def percentile(errors: Sequence[float] | np.ndarray, q: float = 75.0) -> float:
    """``q``-th percentile with linear interpolation between order statistics (numpy default).

    For sorted errors ``e_0 <= ... <= e_{n-1}`` the value is at fractional index ``q/100 (n-1)``.
    Non-finite errors (NaN / inf, e.g. of a lost track or a bad truth point) are an error, not a NaN result.
    """
    e = np.asarray(errors, dtype=np.float64).ravel()
    if len(e) == 0:
        raise ValueError("percentile: no errors given")
    if not np.all(np.isfinite(e)):
        raise ValueError(f"percentile: {int(np.sum(~np.isfinite(e)))} non-finite errors")
    return float(np.percentile(e, q))


def empirical_cdf(errors: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Empirical CDF as step-plot points: sorted errors ``x`` and ``F_i = (i + 1) / n`` (with ties, the last
    of equal errors carries the fraction ``<=`` it; drawn with ``where="post"`` the steps are exact).

    Its ``q`` crossing is not :func:`percentile`'s value (that interpolates); the figures that quote
    :func:`percentile` draw :func:`percentile_cdf` instead."""
    e = np.sort(np.asarray(errors, dtype=np.float64).ravel())
    if len(e) == 0:
        raise ValueError("empirical_cdf: no errors given")
    return e, np.arange(1, len(e) + 1, dtype=np.float64) / len(e)


def cdf_at(errors: Sequence[float] | np.ndarray, x: float | np.ndarray) -> float | np.ndarray:
    """Fraction of errors ``<= x`` (non-finite errors, e.g. of a lost track, are an error, not a silent miss)."""
    e = np.sort(np.asarray(errors, dtype=np.float64).ravel())
    if len(e) == 0:
        raise ValueError("cdf_at: no errors given")
    if not np.all(np.isfinite(e)):
        raise ValueError(f"cdf_at: {int(np.sum(~np.isfinite(e)))} non-finite errors")
    r = np.searchsorted(e, np.asarray(x, dtype=np.float64), side="right") / len(e)
    return float(r) if np.ndim(r) == 0 else r


def summarize(errors: Sequence[float] | np.ndarray) -> dict[str, float]:
    """``{"n", "mean", "median", "p75", "rmse", "max"}`` of a set of errors (m); non-finite errors are an error."""
    e = np.asarray(errors, dtype=np.float64).ravel()
    if len(e) == 0:
        raise ValueError("summarize: no errors given")
    if not np.all(np.isfinite(e)):
        raise ValueError(f"summarize: {int(np.sum(~np.isfinite(e)))} non-finite errors")
    return {"n": int(len(e)), "mean": float(e.mean()), "median": float(np.median(e)),
            "p75": percentile(e, 75.0), "rmse": float(np.sqrt(np.mean(e ** 2))), "max": float(e.max())}
