"""Heuristic drift elimination (HDE): pull the step heading onto the building's corridor axes.

Indoor walks (and city streets) mostly follow a few dominant directions, 90 degrees apart. HDE
(Borenstein, Ojeda & Kwanmuang, "Heuristic reduction of gyro drift in IMU-based personnel
tracking systems", 2009; Jimenez et al., "Improved heuristic drift elimination (iHDE) for
pedestrian navigation in complex buildings", IPIN 2011) uses that: while the walker goes
straight and the heading is within a few degrees of a dominant direction, the slowly drifting
heading offset is nudged towards it. It corrects what no magnetometer test can, the gyro drift
that MDR's coasting leaves, and what the magnetometer gets wrong over long disturbed stretches.

Per step ``k`` with heading ``h_k`` (radians CCW from east, after the filter and the heading
offset) and length ``L_k``, the output heading is ``h_k + delta``, where the correction ``delta``
(0 at the start) changes only on *straight* steps: the last ``window`` step headings all lie
within ``straight_deg`` of ``h_k``. On such a step, ``d`` is the dominant direction nearest to
``h_k + delta`` (the axis ``a`` plus a multiple of 90 deg) and, if ``e = d - (h_k + delta)`` is
within ``snap_deg``, ``delta += gain * e``. Turns, diagonal corridors and wandering (``|e| >
snap_deg``) leave ``delta`` alone.

The axis ``a``: ``PDRConfig.hde_axis_deg`` when the building's orientation is known (from its
floor plan: like the declination, a property of the venue, not of the walk), else estimated on
the way (``hde_axis_deg: null``): the length-weighted circular mean of ``4 (h + delta)`` over
the straight steps so far, used once ``hde_min_length_m`` of straight walking is in.

Causal and stateful (:class:`DriftEliminator`): batch (:func:`src.pdr.pipeline.run_pdr`) runs it
over all steps, streaming (:class:`src.pdr.online.StreamingPDR`) over each emitted batch, and
the two give the same floats. The step heading variance that GES and the fusion read is left as
the heading filter computed it (HDE adds no claim of its own).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numba as nb
import numpy as np

from src.pdr.kernel import _wrap, integrate_steps

__all__ = ["DriftEliminator", "hde_headings", "drift_eliminated", "axis_of_points"]

# state slots: correction, sum L cos 4h, sum L sin 4h, straight length so far, steps seen, ring...
_DELTA, _ZC, _ZS, _ACC, _N, _RING = 0, 1, 2, 3, 4, 5


@nb.njit(cache=True, error_model="numpy")
def hde_headings(h, length, state, window, straight, snap, gain, axis, has_axis, min_len, out):  # pragma: no cover
    """Advance the HDE ``state`` over the step headings ``h`` (rad) / lengths; write ``out``."""
    quarter = 0.5 * math.pi
    for k in range(h.shape[0]):
        n = int(state[_N])
        # straight: the previous `window` raw headings within `straight` of this one
        ok = n >= window
        if ok:
            for j in range(window):
                if abs(_wrap(state[_RING + (n - 1 - j) % window] - h[k])) >= straight:
                    ok = False
                    break
        th = h[k] + state[_DELTA]
        if ok:
            c4 = math.cos(4.0 * th)
            s4 = math.sin(4.0 * th)
            state[_ZC] += length[k] * c4
            state[_ZS] += length[k] * s4
            state[_ACC] += length[k]
            a = axis
            use = has_axis
            if not has_axis and state[_ACC] >= min_len:
                a = 0.25 * math.atan2(state[_ZS], state[_ZC])
                use = True
            if use:
                d = a + quarter * math.floor((th - a) / quarter + 0.5)
                e = _wrap(d - th)
                if abs(e) < snap:
                    state[_DELTA] += gain * e
                    th = h[k] + state[_DELTA]
        out[k] = _wrap(th)
        state[_RING + n % window] = h[k]
        state[_N] = n + 1


class DriftEliminator:
    """Causal HDE over successive batches of steps (parameters from :class:`PDRConfig`)."""

    def __init__(self, cfg) -> None:
        self.window = int(cfg.hde_window)
        self.straight = math.radians(cfg.hde_straight_deg)
        self.snap = math.radians(cfg.hde_snap_deg)
        self.gain = float(cfg.hde_gain)
        self.has_axis = cfg.hde_axis_deg is not None
        self.axis = math.radians(cfg.hde_axis_deg) if self.has_axis else 0.0
        self.min_len = float(cfg.hde_min_length_m)
        self.state = np.zeros(_RING + self.window)

    @property
    def correction(self) -> float:
        """Current heading correction, rad."""
        return float(self.state[_DELTA])

    def __call__(self, heading: np.ndarray, length: np.ndarray) -> np.ndarray:
        """Corrected headings of the next steps (wrapped to (-pi, pi])."""
        h = np.ascontiguousarray(heading, dtype=np.float64)
        out = np.empty_like(h)
        hde_headings(h, np.ascontiguousarray(length, dtype=np.float64), self.state, self.window, self.straight,
                     self.snap, self.gain, self.axis, self.has_axis, self.min_len, out)
        return out


def drift_eliminated(res, cfg):
    """``res`` (a :class:`src.pdr.pipeline.PDRResult` before HDE) with HDE of ``cfg`` applied: how
    ``run_pdr`` applies it, and how the cross-validation applies HDE variants to one filter run."""
    psi = DriftEliminator(cfg)(res.heading, res.length)
    xy = np.empty_like(res.xy)
    integrate_steps(res.length, psi, 0.0, float(res.xy[0, 0]), float(res.xy[0, 1]), psi, xy)
    return replace(res, heading=psi, xy=xy, config=cfg)


def axis_of_points(xy: np.ndarray) -> tuple[float, float]:
    """``(axis_deg, coherence)`` of a polyline (e.g. surveyed points on a floor plan): the
    length-weighted circular mean of 4x the segment directions, divided by 4 (degrees CCW from
    east, in [-45, 45)), and how well the segments agree with it (1 = all along the axes)."""
    d = np.diff(np.asarray(xy, dtype=np.float64).reshape(-1, 2), axis=0)
    seg = np.hypot(d[:, 0], d[:, 1])
    if not np.sum(seg) > 0:
        raise ValueError("axis_of_points needs at least two distinct points")
    z = np.sum(seg * np.exp(4j * np.arctan2(d[:, 1], d[:, 0])))
    return float(np.rad2deg(np.angle(z) / 4.0)), float(abs(z) / np.sum(seg))
