"""The phone's own orientation as a PDR heading: the anchor any PDR must beat.

Both IPIN ``AHRS`` lines and ILC ``TYPE_ROTATION_VECTOR`` are Android's fused orientation, a unit
quaternion rotating device vectors into ENU (x east, y magnetic north, z up). The heading of the
device forward axis ``f`` is ``psi = atan2(v_north, v_east)`` with ``v = R(q) f`` (CCW from
magnetic east, the convention of :mod:`src.pdr.pipeline`). :func:`run_phone_pdr` keeps the PDR's
own steps and lengths (so only the heading differs) and replaces each step's heading by the
circular mean of the phone heading over the same samples the PDR averages over.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.kernel import integrate_steps
from src.pdr.pipeline import PDRResult, heading_offset, resolve_heading_mode, run_pdr, start_of
from src.utils.errors import DataError

__all__ = ["phone_heading_samples", "run_phone_pdr"]


def phone_heading_samples(rec: Recording, forward=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Phone heading (rad, CCW from magnetic east) of ``forward`` at every sample time ``rec.t``."""
    po = rec.phone_orientation
    if po is None or len(po) < 2:
        raise DataError(rec.source or rec.name, "the recording has no phone orientation "
                                                "(IPIN AHRS lines / ILC TYPE_ROTATION_VECTOR)")
    w, x, y, z = po[:, 1], po[:, 2], po[:, 3], po[:, 4]
    f = np.asarray(forward, dtype=np.float64)
    f = f / np.linalg.norm(f)
    ve = (1 - 2 * (y * y + z * z)) * f[0] + 2 * (x * y - w * z) * f[1] + 2 * (x * z + w * y) * f[2]
    vn = 2 * (x * y + w * z) * f[0] + (1 - 2 * (x * x + z * z)) * f[1] + 2 * (y * z - w * x) * f[2]
    psi = np.unwrap(np.arctan2(vn, ve))
    return np.interp(rec.t, po[:, 0], psi)


def run_phone_pdr(rec: Recording, cfg: PDRConfig | None = None) -> PDRResult:
    """PDR with the phone's own heading: steps and lengths from :func:`run_pdr`, heading from the phone.

    The heading alignment follows ``cfg.heading_mode`` exactly as for the PDR (absolute:
    ``-declination``; gt_segment: rotated onto the first ground-truth segment).
    """
    cfg = replace(cfg or PDRConfig(), use_mdr=False)
    base = run_pdr(rec, cfg)
    psi_s = phone_heading_samples(rec, cfg.forward_axis)
    c = np.concatenate([[0.0], np.cumsum(np.cos(psi_s))])
    s = np.concatenate([[0.0], np.cumsum(np.sin(psi_s))])
    max_stride = max(2, int(round(cfg.max_stride_s * rec.fs)))
    idx = base.step_idx
    prev = np.concatenate([[-1], idx[:-1]]) if idx.size else idx
    lo = np.maximum(prev, idx - max_stride) + 1
    hi = idx + 1
    raw = np.arctan2(s[hi] - s[lo], c[hi] - c[lo]) if cfg.heading_average else psi_s[idx]
    mode = resolve_heading_mode(cfg, rec)
    off = heading_offset(mode, cfg, base.step_t, raw, base.length, rec.gt_points, rec.source)
    psi = np.empty_like(raw)
    xy = np.empty((raw.shape[0] + 1, 2))
    _, xy0 = start_of(cfg, rec)
    integrate_steps(base.length, raw, off, float(xy0[0]), float(xy0[1]), psi, xy)
    hs = psi_s + off
    return replace(base, heading=psi, xy=xy, heading_samples=np.arctan2(np.sin(hs), np.cos(hs)), heading_offset=off,
                   alpha=np.zeros_like(base.alpha), meta={**base.meta, "heading_source": "phone"})
