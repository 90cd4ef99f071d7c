"""Offline Rauch-Tung-Striebel smoothing of the Kalman magnetic-offset filter (``mdr_kf_smooth``).

The causal offset filter (:mod:`src.pdr.kernel`, ``mdr_mode="kf"``) estimates the offset ``d``
between the gyro-propagated heading and magnetic north from the field measured *so far*: while the
field is disturbed the walker coasts on the gyro from the last trusted stretch, and the error
grows with the coasting time. Offline, the trusted stretch *after* the disturbance is known too.
For the filter's model (``d`` a random walk, ``P`` growing by ``q dt`` per sample) the RTS
backward pass is, per sample ``k`` (filtered ``d_f``, ``P_f``)::

    C_k   = P_f[k] / (P_f[k] + q dt)
    d_s[k] = d_f[k] + C_k wrap(d_s[k+1] - d_f[k])
    P_s[k] = P_f[k] + C_k^2 (P_s[k+1] - P_f[k] - q dt)

so a coasting stretch is bridged between the trusted fields on both sides, weighted by how much
each is trusted. The smoothed offset replaces the filtered one in every per-sample heading, the
step headings (circular mean over the same sample windows as the kernel) and variances, and the
output quaternions. Not causal: :func:`src.pdr.pipeline.run_pdr` only, never
:class:`src.pdr.online.StreamingPDR`.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from src.pdr.blend import rotate_about_up, step_headings, wrap_angle
from src.pdr.core import StepArrays
from src.pdr.kernel import _wrap as _wrap_scalar  # the kernel's (-pi, pi] wrap, inlined by numba

__all__ = ["rts_offset", "apply_smoothed_offset"]


@nb.njit(cache=True, error_model="numpy")
def _rts(d_f, p_f, qdt, d_s, p_s):  # pragma: no cover - numba
    n = d_f.shape[0]
    if n == 0:
        return
    d_s[n - 1] = d_f[n - 1]
    p_s[n - 1] = p_f[n - 1]
    for k in range(n - 2, -1, -1):
        pp = p_f[k] + qdt
        c = p_f[k] / pp if pp > 0.0 else 0.0
        d_s[k] = _wrap_scalar(d_f[k] + c * _wrap_scalar(d_s[k + 1] - d_f[k]))
        p_s[k] = p_f[k] + c * c * (p_s[k + 1] - pp)


def rts_offset(d_f: np.ndarray, p_f: np.ndarray, q: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed ``(d_s, P_s)`` from the filtered offset ``d_f`` (rad) and variance ``P_f`` (rad^2),
    random-walk density ``q`` (rad^2/s), sample interval ``dt`` (s)."""
    d_f = np.ascontiguousarray(d_f, dtype=np.float64)
    p_f = np.ascontiguousarray(p_f, dtype=np.float64)
    d_s = np.empty_like(d_f)
    p_s = np.empty_like(p_f)
    _rts(d_f, p_f, float(q) * float(dt), d_s, p_s)
    return d_s, p_s



def apply_smoothed_offset(out: dict[str, np.ndarray], steps: StepArrays, q: float, dt: float, n_window: int,
                          max_stride: int, heading_average: bool) -> StepArrays:
    """Replace the filtered offset by the RTS-smoothed one in the kernel outputs ``out`` (in place:
    ``psi_raw``, ``var``, ``q``) and return the steps with their headings / variances recomputed."""
    d_f = out["doff"]
    d_s, p_s = rts_offset(d_f, out["var"], q, dt)
    delta = wrap_angle(d_s - d_f)
    psi = wrap_angle(out["psi_raw"] + delta)
    out["psi_raw"][:] = psi
    out["var"][:] = p_s
    # rotate the output attitude about "up" by the correction: q <- q_z(delta) (x) q
    out["q"][:] = rotate_about_up(out["q"], delta)
    if len(steps) == 0:
        return steps
    psi_step = step_headings(psi, steps.idx, n_window, max_stride, heading_average)
    return StepArrays(steps.idx, steps.weinberg_range, steps.length, psi_step, p_s[steps.idx].copy())
