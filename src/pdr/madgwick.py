"""Madgwick's gradient-descent MARG orientation filter, written for numba, with an MDR weight.

Conventions
-----------
* Earth frame: NWU -- x = magnetic north (horizontal), y = west, z = up. This is the frame of
  Madgwick's original derivation (gravity reference ``[0, 0, 1]``, field reference
  ``[b_x, 0, b_z]``), the same as ``ahrs.filters.Madgwick`` and ``imufusion`` with
  ``CONVENTION_NWU``.
* Quaternion ``q = [w, x, y, z]`` rotates sensor-frame vectors into the earth frame:
  ``v_earth = q (x) v_sensor (x) q*``; ``R(q)`` is the matching rotation matrix.
* Device frame: Android/iOS (x right, y top, z out of the screen); the accelerometer reads
  ``+g`` on an axis pointing up (Android's convention, the specific force). iOS CoreMotion reports
  acceleration in g with the opposite sign (``-1`` on an axis pointing up): convert it by negating the
  accelerometer (and multiplying by g); unconverted, the filter turns the wrong way and the track comes
  out mirrored (:func:`src.pdr.pipeline.input_warnings` warns when the learned magnetic dip is negative).

Update (one sample, rate ``1/dt``)::

    q_dot = 1/2 q (x) [0, w]  -  beta * grad / |grad|
    grad  = J_g^T f_g(q, a)  +  alpha * J_b^T f_b(q, b, m)
    q    <- normalise(q + q_dot dt)

``f_g``/``f_b`` are the gravity/field objective functions of Madgwick (2010) with the field
reference ``b`` re-estimated from the measurement each step (``h = R(q) m``,
``b = [sqrt(h_x^2 + h_y^2), 0, h_z]``), so the filter never needs the local inclination.
``alpha`` in [0, 1] is the magnetic-disturbance-rejection (MDR) weight: ``alpha = 1`` is the
standard MARG filter, ``alpha = 0`` is the IMU (gyro + accelerometer) filter, whose gravity
gradient has no yaw component, so yaw then comes from the gyroscope alone.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["madgwick_update", "madgwick_step", "madgwick_step_n", "madgwick_filter", "ecompass_quaternion", "quat_to_matrix",
           "forward_heading"]


@nb.njit(cache=True, inline="always")
def madgwick_update(q, gx, gy, gz, ax, ay, az, mx, my, mz, alpha, beta, dt):  # pragma: no cover - numba
    """In-place Madgwick MARG update of ``q`` (float64[4]); ``alpha`` weights the magnetometer term.

    ``alpha <= 0`` or a zero field vector gives the IMU update; a zero acceleration vector gives
    pure gyro integration.
    """
    q[0], q[1], q[2], q[3] = madgwick_step(q[0], q[1], q[2], q[3], gx, gy, gz, ax, ay, az, mx, my, mz, alpha, beta, dt)


@nb.njit(cache=True, inline="always")
def madgwick_step(qw, qx, qy, qz, gx, gy, gz, ax, ay, az, mx, my, mz, alpha, beta, dt):  # pragma: no cover - numba
    """:func:`madgwick_update` on scalars: returns the updated ``(w, x, y, z)`` (the same operations
    in the same order; lets a caller keep the quaternion in registers)."""
    return madgwick_step_n(qw, qx, qy, qz, gx, gy, gz, ax, ay, az, math.sqrt(ax * ax + ay * ay + az * az),
                           mx, my, mz, alpha, beta, dt)


@nb.njit(cache=True, inline="always")
def madgwick_step_n(qw, qx, qy, qz, gx, gy, gz, ax, ay, az, an, mx, my, mz, alpha, beta, dt):  # pragma: no cover
    """:func:`madgwick_step` given ``an = |a|`` (the PDR kernel needs |a| for its step detector too)."""
    # rate of change from the gyroscope
    dw = 0.5 * (-qx * gx - qy * gy - qz * gz)
    dx = 0.5 * (qw * gx + qy * gz - qz * gy)
    dy = 0.5 * (qw * gy - qx * gz + qz * gx)
    dz = 0.5 * (qw * gz + qx * gy - qy * gx)
    if an > 0.0:
        ia = 1.0 / an  # one division and three products (the divisions are the costly part)
        ax *= ia
        ay *= ia
        az *= ia
        # gravity objective f_g = R(q)^T [0,0,1] - a and gradient J_g^T f_g
        f1 = 2.0 * (qx * qz - qw * qy) - ax
        f2 = 2.0 * (qw * qx + qy * qz) - ay
        f3 = 2.0 * (0.5 - qx * qx - qy * qy) - az
        s0 = -2.0 * qy * f1 + 2.0 * qx * f2
        s1 = 2.0 * qz * f1 + 2.0 * qw * f2 - 4.0 * qx * f3
        s2 = -2.0 * qw * f1 + 2.0 * qz * f2 - 4.0 * qy * f3
        s3 = 2.0 * qx * f1 + 2.0 * qy * f2
        mn = math.sqrt(mx * mx + my * my + mz * mz)
        if alpha > 0.0 and mn > 0.0:
            im = 1.0 / mn
            mx *= im
            my *= im
            mz *= im
            # field in the earth frame h = R(q) m, reference b = [|h_xy|, 0, h_z]
            hx = (1.0 - 2.0 * (qy * qy + qz * qz)) * mx + 2.0 * (qx * qy - qw * qz) * my + 2.0 * (qx * qz + qw * qy) * mz
            hy = 2.0 * (qx * qy + qw * qz) * mx + (1.0 - 2.0 * (qx * qx + qz * qz)) * my + 2.0 * (qy * qz - qw * qx) * mz
            hz = 2.0 * (qx * qz - qw * qy) * mx + 2.0 * (qy * qz + qw * qx) * my + (1.0 - 2.0 * (qx * qx + qy * qy)) * mz
            bx = math.sqrt(hx * hx + hy * hy)
            bz = hz
            g1 = 2.0 * bx * (0.5 - qy * qy - qz * qz) + 2.0 * bz * (qx * qz - qw * qy) - mx
            g2 = 2.0 * bx * (qx * qy - qw * qz) + 2.0 * bz * (qw * qx + qy * qz) - my
            g3 = 2.0 * bx * (qw * qy + qx * qz) + 2.0 * bz * (0.5 - qx * qx - qy * qy) - mz
            t0 = -2.0 * bz * qy * g1 + (-2.0 * bx * qz + 2.0 * bz * qx) * g2 + 2.0 * bx * qy * g3
            t1 = 2.0 * bz * qz * g1 + (2.0 * bx * qy + 2.0 * bz * qw) * g2 + (2.0 * bx * qz - 4.0 * bz * qx) * g3
            t2 = ((-4.0 * bx * qy - 2.0 * bz * qw) * g1 + (2.0 * bx * qx + 2.0 * bz * qz) * g2
                  + (2.0 * bx * qw - 4.0 * bz * qy) * g3)
            t3 = (-4.0 * bx * qz + 2.0 * bz * qx) * g1 + (-2.0 * bx * qw + 2.0 * bz * qy) * g2 + 2.0 * bx * qx * g3
            s0 += alpha * t0
            s1 += alpha * t1
            s2 += alpha * t2
            s3 += alpha * t3
        sn = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3)
        if sn > 0.0:
            bs = beta / sn
            dw -= bs * s0
            dx -= bs * s1
            dy -= bs * s2
            dz -= bs * s3
    qw += dw * dt
    qx += dx * dt
    qy += dy * dt
    qz += dz * dt
    # 1/|q|: |q|^2 = 1 + e with |e| ~ (|w| dt / 2)^2 + (beta dt)^2, tiny at phone rates, so the series
    # (1 + e)^(-1/2) to e^4 (truncation < 63/256 |e|^5 < 3e-16 for |e| < 1e-3) replaces sqrt + division
    # on the filter's latency chain; otherwise the exact form
    nq = qw * qw + qx * qx + qy * qy + qz * qz
    e = nq - 1.0
    if abs(e) < 1e-3:
        iq = 1.0 + e * (-0.5 + e * (0.375 + e * (-0.3125 + e * 0.2734375)))
    else:
        iq = 1.0 / math.sqrt(nq)
    return qw * iq, qx * iq, qy * iq, qz * iq


@nb.njit(cache=True, error_model="numpy")
def _madgwick_run(gyr, acc, mag, alpha, beta, dt, q0, out):  # pragma: no cover - numba
    q = q0.copy()
    n = acc.shape[0]
    use_mag = mag.shape[0] == n
    for k in range(n):
        if use_mag:
            madgwick_update(q, gyr[k, 0], gyr[k, 1], gyr[k, 2], acc[k, 0], acc[k, 1], acc[k, 2],
                            mag[k, 0], mag[k, 1], mag[k, 2], alpha[k], beta, dt)
        else:
            madgwick_update(q, gyr[k, 0], gyr[k, 1], gyr[k, 2], acc[k, 0], acc[k, 1], acc[k, 2],
                            0.0, 0.0, 0.0, 0.0, beta, dt)
        out[k, 0] = q[0]
        out[k, 1] = q[1]
        out[k, 2] = q[2]
        out[k, 3] = q[3]


def madgwick_filter(gyr: np.ndarray, acc: np.ndarray, mag: np.ndarray | None, fs: float, beta: float = 0.1,
                    q0: np.ndarray | None = None, alpha: np.ndarray | float = 1.0) -> np.ndarray:
    """Run the Madgwick filter over whole arrays.

    Parameters
    ----------
    gyr, acc, mag : ndarray (N, 3)
        rad/s, any unit (normalised), any unit (normalised). ``mag=None`` = IMU filter.
    fs : float
        Sampling rate, Hz.
    beta : float
        Filter gain (rad/s).
    q0 : ndarray (4,), optional
        Initial quaternion; default :func:`ecompass_quaternion` of the first sample.
    alpha : float or ndarray (N,)
        Magnetometer weight per sample (1 = MARG, 0 = IMU).

    Returns
    -------
    ndarray (N, 4)
        Quaternion *after* each sample's update.
    """
    gyr = np.ascontiguousarray(gyr, dtype=np.float64)
    acc = np.ascontiguousarray(acc, dtype=np.float64)
    n = acc.shape[0]
    m = np.zeros((0, 3)) if mag is None else np.ascontiguousarray(mag, dtype=np.float64)
    if q0 is None:
        q0 = ecompass_quaternion(acc[0], None if mag is None else m[0])
    a = np.broadcast_to(np.asarray(alpha, dtype=np.float64), (n,)).copy()
    out = np.empty((n, 4))
    _madgwick_run(gyr, acc, m, a, float(beta), 1.0 / float(fs), np.asarray(q0, dtype=np.float64), out)
    return out


def ecompass_quaternion(acc: np.ndarray, mag: np.ndarray | None = None) -> np.ndarray:
    """Quaternion (sensor -> NWU earth) from one accelerometer (+ magnetometer) sample.

    Without a magnetometer the yaw is chosen so that the device x axis projects onto north.
    """
    up = np.asarray(acc, dtype=np.float64)
    up = up / np.linalg.norm(up)
    if mag is not None and np.linalg.norm(mag) > 0:
        m = np.asarray(mag, dtype=np.float64)
        north = m - np.dot(m, up) * up
    else:
        north = np.array([1.0, 0.0, 0.0]) - up[0] * up
        if np.linalg.norm(north) < 1e-6:
            north = np.array([0.0, 1.0, 0.0]) - up[1] * up
    north /= np.linalg.norm(north)
    west = np.cross(up, north)
    r = np.vstack([north, west, up])  # rows: earth axes in sensor coordinates -> R (sensor->earth)
    return _matrix_to_quat(r)


def _matrix_to_quat(r: np.ndarray) -> np.ndarray:
    tr = np.trace(r)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s])
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s])
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) ``[w, x, y, z]`` (sensor -> earth)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def forward_heading(q: np.ndarray, forward=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Heading psi (rad, CCW from *magnetic* east) of the device ``forward`` axis projected horizontally.

    With the NWU frame, ``v = R(q) f = (v_n, v_w, v_u)``; east = ``-v_w``, so
    ``psi = atan2(v_n, -v_w)``; the compass azimuth is ``pi/2 - psi``.
    """
    v = quat_to_matrix(q) @ np.asarray(forward, dtype=np.float64)
    return np.arctan2(v[..., 0], -v[..., 1])
