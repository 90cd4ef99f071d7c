"""The typed, time-aligned IMU recording every reader produces.

A :class:`Recording` holds accelerometer, gyroscope and magnetometer samples that were
resampled onto ONE uniform time grid ``t`` (rate ``fs``), plus whatever ground truth the source
file carries. Frames and units are fixed:

* ``acc``: (N, 3) specific force in m/s^2 in the device frame, gravity included (a phone lying
  flat, screen up, reads about +9.81 on z).
* ``gyr``: (N, 3) angular rate in rad/s, device frame, or ``None``.
* ``mag``: (N, 3) magnetic flux density in microtesla, device frame, or ``None``.
* ``gt_points``: (P, 3) rows ``[t, east, north]`` -- time on the same clock as ``t`` and metres
  in a local east/north frame whose origin is ``origin_wgs84`` (the first surveyed point), or,
  for ILC 2.0 files, the floor plan's own ``[x, y]`` frame (``meta["gt_frame"] == "floor_plan"``).
* ``phone_orientation``: (M, 5) rows ``[t, w, x, y, z]`` -- the phone's own orientation estimate
  (IPIN ``AHRS`` lines, Android ``TYPE_ROTATION_VECTOR``): unit quaternion rotating device-frame
  vectors into Android's ENU world frame (x east, y magnetic north, z up), at its own irregular
  times on the clock of ``t``; or ``None``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from src.utils.errors import DataError

__all__ = ["Recording", "grid_tolerance", "GT_SPAN_TOLERANCE_S"]

#: Seconds a ground-truth point may lie before the first or after the last IMU sample and still be scored
#: (against the position at the nearest end; at walking pace about 1.4 m per second outside): real logs put
#: a point a little outside the samples (the twelve ILC logs of data/imu start their first waypoint up to
#: 0.123 s before the first sample, the ILC excerpt of tests/fixtures/imu, cut from one of them, 1.011 s;
#: the IPIN logs keep every POSI point inside); beyond it the point is outside the recording.
GT_SPAN_TOLERANCE_S = 1.5


def grid_tolerance(fs: float, t: np.ndarray) -> float:
    """Largest departure of a sample interval from ``1 / fs`` that still counts as the uniform grid: it
    follows the interval and the magnitude of the time stamps (Unix-epoch seconds carry ~1e-7 s rounding)."""
    return 1e-6 / fs + 8.0 * np.finfo(np.float64).eps * float(np.max(np.abs(t[[0, -1]])))


@dataclass
class Recording:
    """A uniformly sampled, time-aligned IMU recording with optional ground truth.

    Parameters
    ----------
    t : ndarray (N,)
        Sample times in seconds, float64, strictly increasing with spacing ``1/fs``
        (``t[k] = t[0] + k / fs``).
    fs : float
        Sampling rate in Hz.
    acc : ndarray (N, 3)
        Accelerometer, m/s^2, gravity included, device frame.
    gyr : ndarray (N, 3) or None
        Gyroscope, rad/s, device frame.
    mag : ndarray (N, 3) or None
        Magnetometer, microtesla, device frame.
    name : str
        Short human-readable name.
    source : str
        Path of the file or folder it was read from.
    gt_points : ndarray (P, 3) or None
        Surveyed points ``[t, east, north]`` (s, m, m) on the clock of ``t``.
    gt_steps : int or None
        Known number of steps walked.
    gt_distance : float or None
        Known walked distance in metres (for surveyed points: the length of the polyline through
        them).
    origin_wgs84 : (lat, lon) or None
        Geodetic origin of the east/north frame (degrees).
    gt_closed_loop : bool
        True when the walk is known to end where it started (loop-closure error is meaningful).
    meta : dict
        Provenance: reader name, repairs applied, clock mapping, original rates, units.
    phone_orientation : ndarray (M, 5) or None
        ``[t, w, x, y, z]`` rows of the phone's own orientation (device -> ENU), see above.
    """

    t: np.ndarray
    fs: float
    acc: np.ndarray
    gyr: np.ndarray | None = None
    mag: np.ndarray | None = None
    name: str = ""
    source: str = ""
    gt_points: np.ndarray | None = None
    gt_steps: int | None = None
    gt_distance: float | None = None
    origin_wgs84: tuple[float, float] | None = None
    gt_closed_loop: bool = False
    meta: dict[str, Any] = field(default_factory=dict)
    phone_orientation: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.t = np.ascontiguousarray(self.t, dtype=np.float64)
        self.acc = np.ascontiguousarray(self.acc, dtype=np.float64)
        if self.gyr is not None:
            self.gyr = np.ascontiguousarray(self.gyr, dtype=np.float64)
        if self.mag is not None:
            self.mag = np.ascontiguousarray(self.mag, dtype=np.float64)
        if self.gt_points is not None:
            self.gt_points = np.asarray(self.gt_points, dtype=np.float64).reshape(-1, 3)
        if self.phone_orientation is not None:
            self.phone_orientation = np.asarray(self.phone_orientation, dtype=np.float64).reshape(-1, 5)
        self.fs = float(self.fs)
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self) -> None:
        """Raise :class:`DataError` unless shapes, timing and values are consistent."""
        src = self.source or self.name or None
        n = self.t.shape[0]
        if self.t.ndim != 1 or n < 2:
            raise DataError(src, f"recording needs at least 2 samples, got shape {self.t.shape}")
        if not (self.fs > 0 and np.isfinite(self.fs)):
            raise DataError(src, f"invalid sampling rate fs={self.fs}")
        dt = np.diff(self.t)
        if not np.all(dt > 0):
            raise DataError(src, "recording time stamps are not strictly increasing")
        # a uniform grid up to float rounding: the tolerance follows the sample interval and the
        # magnitude of the time stamps (Unix-epoch seconds carry ~1e-7 s rounding), not the duration
        tol = grid_tolerance(self.fs, self.t)
        if np.max(np.abs(dt - 1.0 / self.fs)) > tol:
            raise DataError(src, f"recording time grid is not uniform at fs={self.fs} Hz")
        for name in ("acc", "gyr", "mag"):
            x = getattr(self, name)
            if x is None:
                continue
            if x.shape != (n, 3):
                raise DataError(src, f"{name} has shape {x.shape}, expected ({n}, 3)")
            if not np.all(np.isfinite(x)):
                raise DataError(src, f"{name} contains NaN or infinite values after resampling")
        if self.gt_points is not None and len(self.gt_points):
            self._validate_gt_span(src)

    def _validate_gt_span(self, src: str | None) -> None:
        """Ground-truth points must be finite and lie within the IMU samples' span (``t[0]`` .. ``t[-1]``,
        up to :data:`GT_SPAN_TOLERANCE_S`): a point after the last sample would be scored against the
        frozen end position, a first point before the first sample would start the PDR before its data."""
        g = self.gt_points
        if not np.all(np.isfinite(g)):
            raise DataError(src, f"gt_points contains NaN or infinite values ({int(np.sum(~np.all(np.isfinite(g), axis=1)))} "
                                 f"of {len(g)} points)")
        t0, t1 = float(self.t[0]), float(self.t[-1])
        early, late = t0 - g[:, 0], g[:, 0] - t1
        out = (early > GT_SPAN_TOLERANCE_S) | (late > GT_SPAN_TOLERANCE_S)
        if np.any(out):
            n_b, n_a = int(np.sum(early > GT_SPAN_TOLERANCE_S)), int(np.sum(late > GT_SPAN_TOLERANCE_S))
            side = ", ".join(s for s in (f"{n_b} before its start" if n_b else "", f"{n_a} after its end" if n_a else "") if s)
            raise DataError(src, f"{int(np.sum(out))} of {len(g)} ground-truth points lie outside the IMU span "
                                 f"{t0:.3f} .. {t1:.3f} s ({side}, by up to {float(np.max(np.maximum(early, late))):.3f} s; "
                                 f"tolerance {GT_SPAN_TOLERANCE_S:g} s): no IMU data to score them against")

    # -------------------------------------------------------------- helpers
    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Duration in seconds (last minus first sample time)."""
        return float(self.t[-1] - self.t[0])

    def slice_time(self, t0: float | None = None, t1: float | None = None) -> "Recording":
        """Return the samples with ``t0 <= t <= t1``; the ground-truth points within the slice's span (up to
        :data:`GT_SPAN_TOLERANCE_S`) are kept, the other ground truth unchanged."""
        lo = 0 if t0 is None else int(np.searchsorted(self.t, t0, side="left"))
        hi = self.n if t1 is None else int(np.searchsorted(self.t, t1, side="right"))
        sl = slice(lo, hi)
        gt = self.gt_points
        if gt is not None and hi > lo:
            gt = gt[(gt[:, 0] >= self.t[lo] - GT_SPAN_TOLERANCE_S) & (gt[:, 0] <= self.t[hi - 1] + GT_SPAN_TOLERANCE_S)]
        return Recording(
            t=self.t[sl], fs=self.fs, acc=self.acc[sl],
            gyr=None if self.gyr is None else self.gyr[sl],
            mag=None if self.mag is None else self.mag[sl],
            name=self.name, source=self.source, gt_points=gt, gt_steps=self.gt_steps,
            gt_distance=self.gt_distance, origin_wgs84=self.origin_wgs84,
            gt_closed_loop=self.gt_closed_loop, meta=dict(self.meta), phone_orientation=self.phone_orientation,
        )

    def __repr__(self) -> str:  # compact: never dump arrays
        sensors = "+".join(s for s in ("acc", "gyr", "mag") if getattr(self, s) is not None)
        gt = []
        if self.gt_points is not None:
            gt.append(f"{len(self.gt_points)} points")
        if self.gt_steps is not None:
            gt.append(f"{self.gt_steps} steps")
        if self.gt_distance is not None:
            gt.append(f"{self.gt_distance:.1f} m")
        return (f"Recording(name={self.name!r}, n={self.n}, fs={self.fs:g} Hz, "
                f"duration={self.duration:.1f} s, sensors={sensors}, gt=[{', '.join(gt)}])")
