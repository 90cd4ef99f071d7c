"""Two-track heading: the MDR heading blended with the no-MDR Madgwick MARG heading (``mdr_blend_nomdr``).

On the IPIN 2023 building the field is disturbed almost everywhere, and the two ways of using it
err in different ways: the MDR track (e.g. the RTS-smoothed offset filter, ``mdr_kf_smooth``)
coasts on the gyro between the few stretches it trusts, so it inherits whatever heading error
those stretches had; the Madgwick MARG filter without MDR averages *every* sample of the field
with its gain ``beta``, so it inherits the mean disturbance along the walk. Their errors are only
partly correlated (the step headings of the two differ by 6-17 deg rms on those logs), so a fixed
convex combination of the two estimates -- the textbook combination of two unbiased estimators
with independent errors of comparable size -- has a smaller error than either on average.

With weight ``w = mdr_blend_nomdr`` (0 = off, 1 = the no-MDR heading alone), per sample and per
step (the step's circular mean over the same sample window as the kernel, :func:`step_headings`)::

    psi = atan2((1 - w) sin psi_mdr + w sin psi_nomdr, (1 - w) cos psi_mdr + w cos psi_nomdr)
    var = (1 - w)^2 var_mdr + w^2 var_nomdr      (independent errors)

and the output attitude is rotated about "up" by ``psi - psi_mdr``. Variance-weighted variant
(``mdr_blend_std_deg = s > 0``, instead of a fixed ``w``): per sample ``w_k = P_k / (P_k + s^2)``
with ``P_k`` the MDR track's posterior heading variance (the smoother's ``P_s`` with
``mdr_kf_smooth``: it grows with the distance from the trusted stretches, so mid-coast the no-MDR
heading takes over smoothly, near a trusted stretch the MDR one) and ``s^2`` a constant variance
for the no-MDR heading; the blended variance is then ``P_k s^2 / (P_k + s^2)``. The no-MDR track is a second
run of the same kernel on the same samples with ``mdr_mode="band", use_mdr=False`` and every
other parameter of the configuration (beta, gyro bias learning, declination); the steps (times,
lengths) stay those of the MDR track. Batch :func:`src.pdr.pipeline.run_pdr` only (it needs both
tracks over the whole walk; :class:`src.pdr.online.StreamingPDR` refuses it). Its weight is chosen
by ``python -m src.pdr.crossval nested=true grid=nested_mdr_blend``.
"""
from __future__ import annotations

import numpy as np

from src.pdr.core import StepArrays

__all__ = ["wrap_angle", "step_headings", "rotate_about_up", "blend_angles", "blend_tracks"]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def step_headings(psi: np.ndarray, idx: np.ndarray, n_window: int, max_stride: int, heading_average: bool) -> np.ndarray:
    """Heading of each step from per-sample headings ``psi``: the kernel's rule (circular mean over
    the samples ``(s0, j]``, ``s0 = max(previous step, j - max_stride, h - 1)``, ``h = (N - 1) / 2``)
    or, without ``heading_average``, the value at the peak."""
    j = np.asarray(idx, dtype=np.int64)
    if j.shape[0] == 0:
        return np.zeros(0)
    if not heading_average:
        return np.asarray(psi, dtype=np.float64)[j].copy()
    h = (n_window - 1) // 2
    prev = np.r_[-1, j[:-1]]
    s0 = np.maximum(np.maximum(prev, j - max_stride), h - 1)
    cs = np.r_[0.0, np.cumsum(np.cos(psi))]
    sn = np.r_[0.0, np.cumsum(np.sin(psi))]
    return np.arctan2(sn[j + 1] - sn[s0 + 1], cs[j + 1] - cs[s0 + 1])


def rotate_about_up(q: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``q_z(delta) (x) q`` for quaternions ``q`` (N, 4) [w, x, y, z] and angles ``delta`` (N,) rad."""
    qq = np.asarray(q, dtype=np.float64)
    hc, hs = np.cos(0.5 * delta), np.sin(0.5 * delta)
    return np.stack([hc * qq[:, 0] - hs * qq[:, 3], hc * qq[:, 1] - hs * qq[:, 2],
                     hc * qq[:, 2] + hs * qq[:, 1], hc * qq[:, 3] + hs * qq[:, 0]], axis=1)


def blend_angles(a: np.ndarray, b: np.ndarray, w: float | np.ndarray) -> np.ndarray:
    """Weighted circular mean (``w`` a scalar or one weight per element) ``atan2((1-w) sin a + w sin b, (1-w) cos a + w cos b)``."""
    return np.arctan2((1.0 - w) * np.sin(a) + w * np.sin(b), (1.0 - w) * np.cos(a) + w * np.cos(b))


def blend_tracks(out: dict[str, np.ndarray], steps: StepArrays, psi_nomdr: np.ndarray, var_nomdr: np.ndarray,
                 w: float, n_window: int, max_stride: int, heading_average: bool, std_nomdr_rad: float = 0.0) -> StepArrays:
    """Blend the no-MDR track (per-sample ``psi_nomdr``, ``var_nomdr``) into the MDR kernel outputs
    ``out`` (in place: ``psi_raw``, ``var``, ``q``) with weight ``w`` or, when ``std_nomdr_rad > 0``,
    the per-sample inverse-variance weight ``P / (P + std_nomdr_rad^2)``; return the steps with their
    headings and variances recomputed (same sample windows as the kernel)."""
    psi_a = out["psi_raw"].astype(np.float64)
    var_a = out["var"].astype(np.float64)
    if std_nomdr_rad > 0:
        s2 = float(std_nomdr_rad) ** 2
        wk = var_a / (var_a + s2)
        psi = blend_angles(psi_a, np.asarray(psi_nomdr, dtype=np.float64), wk)
        var = var_a * s2 / (var_a + s2)
    else:
        psi = blend_angles(psi_a, np.asarray(psi_nomdr, dtype=np.float64), w)
        var = (1.0 - w) ** 2 * var_a + w ** 2 * np.asarray(var_nomdr, dtype=np.float64)
    out["q"][:] = rotate_about_up(out["q"], wrap_angle(psi - psi_a))
    out["psi_raw"][:] = psi
    out["var"][:] = var
    if len(steps) == 0:
        return steps
    return StepArrays(steps.idx, steps.weinberg_range, steps.length,
                      step_headings(psi, steps.idx, n_window, max_stride, heading_average), var[steps.idx].copy())
