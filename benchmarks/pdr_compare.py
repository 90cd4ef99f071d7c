"""Comparisons with reference AHRS implementations: imufusion (x-io Fusion) and ahrs' Madgwick.

* :func:`imufusion_run` runs x-io's C AHRS (``imufusion``) with magnetic rejection and returns its
  quaternions and per-sample ``magnetometer_ignored`` flags.
* :func:`flag_overlap` scores two boolean "magnetometer rejected" masks against each other
  (Jaccard, precision, recall, F1, agreement).
* :func:`compare_disturbance_flags` = our MDR detector (``PDRResult.disturbed``) vs imufusion's
  ``magnetometer_ignored`` on the same recording.
* :func:`ahrs_madgwick` runs ``ahrs.filters.Madgwick.updateMARG`` sample by sample (pure Python,
  slow: ~10 k samples/s) from a given initial quaternion.

Both imufusion and our filter use the NWU earth frame. Note the different semantics: imufusion
ignores the magnetometer when the heading the magnetometer implies differs from the filter's by
more than ``magnetic_rejection`` degrees, and gives up after ``rejection_timeout`` seconds
(re-initialising on the magnetometer), so its flagged stretches are at most that long; the MDR
detector looks at the field itself (windowed magnitude and inclination against a reference) and
flags a disturbance for as long as it lasts.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from src.imu.recording import Recording
from src.imu.streams import G0
from src.pdr.pipeline import PDRResult

__all__ = ["ImufusionRun", "imufusion_run", "flag_overlap", "compare_disturbance_flags", "ahrs_madgwick",
           "angle_diff_deg"]


@dataclass
class ImufusionRun:
    """Output of :func:`imufusion_run`."""

    quaternions: np.ndarray  # (N, 4) [w, x, y, z], sensor -> NWU
    magnetometer_ignored: np.ndarray  # (N,) bool
    magnetic_error_deg: np.ndarray  # (N,)


def imufusion_run(rec: Recording, gain: float = 0.5, magnetic_rejection: float = 10.0,
                  acceleration_rejection: float = 10.0, rejection_timeout_s: float = 5.0,
                  gyroscope_range: float = 2000.0) -> ImufusionRun:
    """Run ``imufusion.Ahrs`` (NWU) over a recording with gyr + acc + mag.

    Units are converted to imufusion's (deg/s, g, uT). ``rejection_timeout_s`` is passed as
    imufusion's ``rejection_timeout`` (seconds in imufusion >= 1.3, where ``sample_rate`` is part
    of the settings).
    """
    import imufusion

    if rec.gyr is None or rec.mag is None:
        raise ValueError("imufusion_run needs gyroscope and magnetometer data")
    settings = imufusion.AhrsSettings(sample_rate=rec.fs, convention=imufusion.CONVENTION_NWU, gain=gain,
                                      gyroscope_range=gyroscope_range, acceleration_rejection=acceleration_rejection,
                                      magnetic_rejection=magnetic_rejection, rejection_timeout=rejection_timeout_s)
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(settings)
    g = np.ascontiguousarray(np.degrees(rec.gyr))
    a = np.ascontiguousarray(rec.acc / G0)
    m = np.ascontiguousarray(rec.mag)
    n = rec.n
    q = np.empty((n, 4))
    ign = np.zeros(n, dtype=bool)
    err = np.empty(n)
    for k in range(n):
        ahrs.update(g[k], a[k], m[k])
        q[k] = ahrs.get_quaternion()
        st = ahrs.get_internal_states()
        ign[k] = st.magnetometer_ignored
        err[k] = st.magnetic_error
    return ImufusionRun(quaternions=q, magnetometer_ignored=ign, magnetic_error_deg=err)


def flag_overlap(pred: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """Overlap of two boolean masks (``pred`` scored against ``ref``).

    Returns ``jaccard`` = |P & R| / |P | R|, ``precision`` = |P & R| / |P|, ``recall`` =
    |P & R| / |R|, ``f1``, ``agreement`` (fraction of equal samples) and the flagged fractions.
    Empty denominators give NaN.
    """
    p = np.asarray(pred, dtype=bool).ravel()
    r = np.asarray(ref, dtype=bool).ravel()
    if p.shape != r.shape:
        raise ValueError(f"mask shapes differ: {p.shape} vs {r.shape}")
    inter = float(np.sum(p & r))
    union = float(np.sum(p | r))
    npred = float(p.sum())
    nref = float(r.sum())
    prec = inter / npred if npred else float("nan")
    rec = inter / nref if nref else float("nan")
    f1 = 2 * prec * rec / (prec + rec) if (npred and nref and prec + rec > 0) else float("nan")
    return {"jaccard": inter / union if union else float("nan"), "precision": prec, "recall": rec, "f1": f1,
            "agreement": float(np.mean(p == r)), "pred_fraction": npred / p.size, "ref_fraction": nref / r.size}


def compare_disturbance_flags(rec: Recording, res: PDRResult, ifu: ImufusionRun | None = None,
                              **imufusion_kw: Any) -> dict[str, Any]:
    """MDR detector (``res.disturbed``) vs imufusion's ``magnetometer_ignored`` on ``rec``.

    Returns :func:`flag_overlap` scores plus the flagged intervals (seconds) of both.
    """
    ifu = ifu or imufusion_run(rec, **imufusion_kw)
    ours = np.asarray(res.disturbed, dtype=bool)
    out: dict[str, Any] = flag_overlap(ours, ifu.magnetometer_ignored)
    out["mdr_intervals_s"] = _intervals(rec.t, ours)
    out["imufusion_intervals_s"] = _intervals(rec.t, ifu.magnetometer_ignored)
    return out


def _intervals(t: np.ndarray, mask: np.ndarray, min_len_s: float = 0.0) -> list[tuple[float, float]]:
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return [(float(t[s]), float(t[e])) for s, e in zip(starts, ends) if t[e] - t[s] >= min_len_s]


def ahrs_madgwick(rec: Recording, beta: float, q0: np.ndarray, n: int | None = None) -> np.ndarray:
    """Quaternions (n, 4) from ``ahrs.filters.Madgwick.updateMARG`` starting at ``q0`` (slow)."""
    from ahrs.filters import Madgwick

    n = rec.n if n is None else min(n, rec.n)
    f = Madgwick(frequency=rec.fs, gain=beta)
    q = np.asarray(q0, dtype=np.float64).copy()
    out = np.empty((n, 4))
    for k in range(n):
        if rec.mag is None:
            q = f.updateIMU(q, rec.gyr[k], rec.acc[k])
        else:
            q = f.updateMARG(q, rec.gyr[k], rec.acc[k], rec.mag[k])
        out[k] = q
    return out


def angle_diff_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Wrapped difference ``a - b`` of angles in radians, returned in degrees in [-180, 180)."""
    return (np.degrees(np.asarray(a) - np.asarray(b)) + 180.0) % 360.0 - 180.0
