"""Synthetic walks with known answers (for tests and benchmarks).

The device lies flat (screen up) with its y axis pointing in the walking direction ``psi(t)``
(radians CCW from east). Sensor readings follow exactly from the earth-frame quantities
(NWU earth frame, see :mod:`src.pdr.madgwick`):

* specific force ``f = (0, 0, g + a_v(t))`` with the gait ``a_v(t) = -A cos(2 pi f_step t)``
  (minima at ``t = k / f_step``, maxima half a period later);
* angular rate ``(0, 0, dpsi/dt)``;
* field ``b = B (cos I, 0, -sin I)`` (magnetic north = x, dip ``I`` below the horizon) plus an
  optional earth-frame disturbance vector on a time interval; true heading = magnetic heading +
  ``-declination`` handling is left to the caller (``declination`` 0 here).
"""
from __future__ import annotations

import numpy as np

from src.imu.recording import Recording

__all__ = ["synthetic_walk", "device_rotation"]


def device_rotation(psi: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) sensor -> NWU for a flat device whose y axis has heading ``psi``."""
    c, s = np.cos(psi), np.sin(psi)
    r = np.zeros(psi.shape + (3, 3))
    # columns: device x, y, z axes in NWU coordinates
    r[..., 0, 0], r[..., 1, 0] = -c, -s       # x_dev = (-cos psi, -sin psi, 0)
    r[..., 0, 1], r[..., 1, 1] = s, -c        # y_dev = (sin psi, -cos psi, 0)  (heading psi)
    r[..., 2, 2] = 1.0                        # z_dev = up
    return r


def synthetic_walk(duration_s: float = 10.0, fs: float = 100.0, step_freq: float = 1.25, amp: float = 2.0,
                   psi0: float = 0.0, yaw_rate: float = 0.0, field_ut: float = 48.0, dip_deg: float = 65.0,
                   disturbance: tuple[float, float, tuple[float, float, float]] | None = None,
                   noise: dict[str, float] | None = None, seed: int = 0, g: float = 9.80665,
                   name: str = "synthetic") -> Recording:
    """Build a :class:`Recording` of a synthetic walk.

    Parameters
    ----------
    duration_s, fs : float
        Length and rate; ``n = round(duration_s * fs) + 1`` samples from t = 0.
    step_freq, amp : float
        Gait frequency (steps/s) and vertical acceleration amplitude (m/s^2).
    psi0, yaw_rate : float
        Heading at t = 0 (rad, CCW from east) and constant turn rate (rad/s).
    field_ut, dip_deg : float
        Undisturbed field magnitude and inclination.
    disturbance : (t0, t1, (dn, dw, du)), optional
        Earth-frame field added (uT) for ``t0 <= t < t1``.
    noise : dict, optional
        White-noise std per sensor: ``{"acc": m/s^2, "gyr": rad/s, "mag": uT}``.
    """
    n = int(round(duration_s * fs)) + 1
    t = np.arange(n) / fs
    psi = psi0 + yaw_rate * t
    r = device_rotation(psi)
    rt = np.swapaxes(r, -1, -2)
    a_v = -amp * np.cos(2 * np.pi * step_freq * t)
    f_e = np.zeros((n, 3))
    f_e[:, 2] = g + a_v
    inc = np.radians(dip_deg)
    b_e = np.tile([field_ut * np.cos(inc), 0.0, -field_ut * np.sin(inc)], (n, 1))
    if disturbance is not None:
        t0, t1, d = disturbance
        sel = (t >= t0) & (t < t1)
        b_e[sel] += np.asarray(d, dtype=np.float64)
    acc = np.einsum("nij,nj->ni", rt, f_e)
    mag = np.einsum("nij,nj->ni", rt, b_e)
    gyr = np.zeros((n, 3))
    gyr[:, 2] = yaw_rate
    if noise:
        rng = np.random.default_rng(seed)
        acc = acc + rng.normal(0, noise.get("acc", 0.0), acc.shape)
        gyr = gyr + rng.normal(0, noise.get("gyr", 0.0), gyr.shape)
        mag = mag + rng.normal(0, noise.get("mag", 0.0), mag.shape)
    return Recording(t=t, fs=fs, acc=acc, gyr=gyr, mag=mag, name=name, source=name,
                     meta={"psi_true": psi, "a_v": a_v})
