"""Cleaning, unit checks and resampling of raw sensor streams into a :class:`Recording`.

Every reader turns its file into raw, irregular streams ``(t, xyz)`` per sensor and hands them to
:func:`build_recording`, so all formats get the same checks and the same documented repairs:

Repairs (recorded in ``Recording.meta["repairs"]``)
    * rows that repeat the previous row exactly (same time stamp, same values) are dropped, and so
      are all-missing rows that share their time stamp with a valid one (a CSV with one line per
      sensor reading, the other sensors' cells empty);
    * an all-zero accelerometer or magnetometer vector (physically impossible: it is what phones
      log before the sensor delivers its first value) is treated as a missing value;
    * missing values (NaN/inf/zero-vector) at the start or the end of a stream are trimmed;
      interior runs of missing values no longer than ``max_nan_s`` (default 0.1 s) are bridged by
      the linear interpolation of the resampling step.

Errors (:class:`~src.utils.errors.DataError`, naming the file)
    * a required sensor is missing or has fewer than 2 valid samples;
    * time stamps that are NaN, decrease, or repeat with different values;
    * interior missing-value runs longer than ``max_nan_s``;
    * gaps between consecutive samples longer than ``max_gap_s`` (default 0.5 s) unless
      ``allow_gaps=True`` (then the gap is interpolated linearly and listed in ``meta["gaps"]``);
    * units that do not look like the declared ones (acceleration in g where m/s^2 is declared,
      angular rate in deg/s where rad/s is declared, magnetic field in nT or gauss where uT is
      declared). Declare the unit (``acc_unit="g"``, ``gyr_unit="deg/s"``, ``mag_unit="nT"``)
      to have it converted.

Resampling
    All sensors are linearly interpolated (``numpy.interp`` per axis) onto one uniform grid
    ``t[k] = t0 + k / fs`` covering the interval where every present sensor has data
    (``t0`` = latest first sample, end = earliest last sample). The default rate is 100 Hz.
    Linear interpolation is exact for the piecewise-linear signal between samples, does not
    overshoot, and is what "time alignment" of asynchronous phone sensors usually means; it
    mildly low-passes when upsampling (e.g. 50 Hz ACCE/MAGN -> 100 Hz in the IPIN logs).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from src.imu.recording import Recording
from src.utils.errors import DataError

__all__ = [
    "G0", "Stream", "clean_stream", "convert_units", "check_units", "check_unit_keys", "resample_linear", "build_recording",
    "ACC_UNITS", "GYR_UNITS", "MAG_UNITS",
]

G0 = 9.80665  #: standard gravity, m/s^2

ACC_UNITS = {"m/s^2": 1.0, "g": G0}
GYR_UNITS = {"rad/s": 1.0, "deg/s": np.pi / 180.0}
MAG_UNITS = {"uT": 1.0, "nT": 1e-3, "G": 100.0, "mG": 0.1}

_SENSOR_LABEL = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}


@dataclass
class Stream:
    """One raw sensor stream: irregular time stamps (s) and (n, 3) values in source units."""

    t: np.ndarray
    x: np.ndarray
    path: str = ""  # the file the stream came from (for error messages)


def clean_stream(stream: Stream, sensor: str, *, max_nan_s: float = 0.1, max_gap_s: float = 0.5,
                 allow_gaps: bool = False, notes: list[str] | None = None,
                 gaps: list[tuple[float, float]] | None = None) -> Stream:
    """Apply the documented repairs to one stream, or raise :class:`DataError`.

    Parameters
    ----------
    stream : Stream
        Raw time stamps (s) and values.
    sensor : {"acc", "gyr", "mag"}
        Which sensor (decides whether a zero vector means "missing").
    max_nan_s : float
        Longest interior run of missing values (in seconds, between the valid samples around it)
        that may be bridged by interpolation.
    max_gap_s : float
        Longest allowed spacing between consecutive valid samples.
    allow_gaps : bool
        Interpolate across longer gaps instead of raising (gaps are appended to ``gaps``).
    notes, gaps : list, optional
        Collect human-readable repair notes / (start, end) gap intervals.

    Returns
    -------
    Stream
        Strictly increasing, finite samples.
    """
    label = _SENSOR_LABEL.get(sensor, sensor)
    path = stream.path or None
    t = np.asarray(stream.t, dtype=np.float64).ravel()
    x = np.asarray(stream.x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] != t.shape[0]:
        raise DataError(path, f"{label} values have shape {x.shape} for {t.shape[0]} time stamps")
    if t.shape[0] < 2:
        raise DataError(path, f"{label} has {t.shape[0]} samples; at least 2 needed")
    if not np.all(np.isfinite(t)):
        raise DataError(path, f"{label} has NaN or infinite time stamps")
    dt = np.diff(t)
    if np.any(dt < 0):
        k = int(np.argmax(dt < 0))
        raise DataError(path, f"{label} time stamps are not monotonic: t[{k + 1}]={t[k + 1]:.6f} s "
                              f"< t[{k}]={t[k]:.6f} s")
    if np.any(dt == 0):
        # an all-missing row sharing its time stamp with a valid one (CSV lines interleaving the
        # sensors: the other sensors' cells empty) is no conflicting duplicate: drop it
        gid = np.concatenate([[0], np.cumsum(dt != 0)])
        empty = np.all(np.isnan(x), axis=1)
        drop = empty & (np.bincount(gid, weights=~empty) > 0)[gid]
        if drop.any():
            t, x = t[~drop], x[~drop]
            dt = np.diff(t)
            if notes is not None:
                notes.append(f"{label}: dropped {int(drop.sum())} empty rows sharing a time stamp with a valid one")
    dup = np.flatnonzero(dt == 0)
    if dup.size:
        same = np.all((x[dup + 1] == x[dup]) | (np.isnan(x[dup + 1]) & np.isnan(x[dup])), axis=1)
        if not np.all(same):
            k = int(dup[np.argmin(same)])
            raise DataError(path, f"{label} has duplicated time stamp t={t[k]:.6f} s with different values")
        keep = np.ones(t.shape[0], dtype=bool)
        keep[dup + 1] = False
        t, x = t[keep], x[keep]
        if notes is not None:
            notes.append(f"{label}: dropped {dup.size} exact duplicate rows")
    bad = ~np.all(np.isfinite(x), axis=1)
    if sensor in ("acc", "mag"):
        zero = np.all(x == 0.0, axis=1)
        if zero.any() and notes is not None:
            notes.append(f"{label}: {int(zero.sum())} all-zero vectors treated as missing")
        bad |= zero
    if bad.all():
        raise DataError(path, f"{label} has no valid (finite, non-zero) samples")
    if bad.any():
        good = np.flatnonzero(~bad)
        lo, hi = good[0], good[-1]
        if notes is not None and (lo > 0 or hi < t.shape[0] - 1):
            notes.append(f"{label}: trimmed {lo} leading and {t.shape[0] - 1 - hi} trailing missing samples")
        inner_bad = bad[lo:hi + 1]
        tt = t[lo:hi + 1]
        if inner_bad.any():
            # interior runs: the span between the valid samples that surround each run
            gi = np.flatnonzero(~inner_bad)
            span = np.diff(tt[gi])
            run = np.diff(gi) > 1
            if run.any():
                worst = float(span[run].max())
                if worst > max_nan_s + 1e-9:
                    k = gi[:-1][run][np.argmax(span[run])]
                    raise DataError(path, f"{label} has a run of NaN/missing values spanning {worst:.3f} s "
                                          f"after t={tt[k]:.3f} s (at most {max_nan_s} s is interpolated)")
                if notes is not None:
                    notes.append(f"{label}: interpolated {int(inner_bad.sum())} NaN/missing samples "
                                 f"in {int(run.sum())} runs")
        keep = ~bad
        t, x = t[keep], x[keep]
    if t.shape[0] < 2:
        raise DataError(path, f"{label} has fewer than 2 valid samples")
    dt = np.diff(t)
    big = np.flatnonzero(dt > max_gap_s)
    if big.size:
        if not allow_gaps:
            k = int(big[np.argmax(dt[big])])
            raise DataError(path, f"{label} has a gap of {dt[k]:.3f} s after t={t[k]:.3f} s "
                                  f"(max {max_gap_s} s; pass allow_gaps=True to interpolate across)")
        if gaps is not None:
            gaps.extend((float(t[k]), float(t[k + 1])) for k in big)
        if notes is not None:
            notes.append(f"{label}: interpolated across {big.size} gaps > {max_gap_s} s")
    return Stream(t=t, x=x, path=stream.path)


def convert_units(x: np.ndarray, sensor: str, unit: str, path: str | None = None) -> np.ndarray:
    """Scale ``x`` from ``unit`` to the canonical unit of ``sensor`` (m/s^2, rad/s, uT)."""
    table = {"acc": ACC_UNITS, "gyr": GYR_UNITS, "mag": MAG_UNITS}[sensor]
    if unit not in table:
        raise DataError(path, f"unknown {_SENSOR_LABEL[sensor]} unit {unit!r}", f"one of {sorted(table)}")
    return x * table[unit]


def check_unit_keys(units: dict[str, Any] | None, path: str | Path | None = None) -> None:
    """Raise :class:`DataError` for a ``units`` key that is no sensor (``{"gyro": ...}`` was ignored)."""
    bad = sorted(str(k) for k in (units or {}) if k not in _SENSOR_LABEL)
    if bad:
        raise DataError(path, f"units: unknown sensor key {', '.join(map(repr, bad))}", "keys acc, gyr, mag")


def check_units(x: np.ndarray, sensor: str, path: str | None = None) -> None:
    """Raise :class:`DataError` if canonical-unit data do not look like canonical units.

    Heuristics (documented limits):

    * accelerometer: the median norm must be 5..15 m/s^2 (gravity dominates any phone
      recording). A median near 1 means the data are in g.
    * gyroscope: the 99.5th percentile of the norm must be below 17.5 rad/s (~1000 deg/s; phones
      saturate at 35 rad/s and people do not spin their phone at that rate for long). Larger
      values mean the data are in deg/s. Slow deg/s data can pass undetected -- declare the unit.
    * magnetometer: the median norm must be 5..500 uT (Earth ~25-65 uT, indoor disturbances a few
      hundred). Values ~20 000+ mean nT, ~0.2-0.7 mean gauss.
    """
    label = _SENSOR_LABEL[sensor]
    norm = np.linalg.norm(x, axis=1)
    if sensor == "acc":
        med = float(np.median(norm))
        if 0.5 <= med <= 2.0:
            raise DataError(path, f"accelerometer median |a| = {med:.3f}: data look like g, not m/s^2",
                            "m/s^2 (pass acc_unit='g' to convert)")
        if not 5.0 <= med <= 15.0:
            raise DataError(path, f"accelerometer median |a| = {med:.3f} m/s^2 is not near gravity (9.81)")
    elif sensor == "gyr":
        p = float(np.percentile(norm, 99.5))
        if p > 17.5:
            raise DataError(path, f"gyroscope 99.5th percentile |w| = {p:.1f}: data look like deg/s, not rad/s",
                            "rad/s (pass gyr_unit='deg/s' to convert)")
    elif sensor == "mag":
        med = float(np.median(norm))
        if med > 5000:
            raise DataError(path, f"magnetometer median |m| = {med:.0f}: data look like nT, not uT",
                            "uT (pass mag_unit='nT' to convert)")
        if med < 2.0:
            raise DataError(path, f"magnetometer median |m| = {med:.3f}: data look like gauss, not uT",
                            "uT (pass mag_unit='G' to convert)")
        if not 5.0 <= med <= 500.0:
            raise DataError(path, f"magnetometer median |m| = {med:.1f} uT is implausible", "5..500 uT")


def resample_linear(t_src: np.ndarray, x_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of (n, 3) ``x_src`` sampled at ``t_src`` onto ``t_dst``."""
    out = np.empty((t_dst.shape[0], x_src.shape[1]), dtype=np.float64)
    for j in range(x_src.shape[1]):
        out[:, j] = np.interp(t_dst, t_src, x_src[:, j])
    return out


def build_recording(streams: dict[str, Stream | None], *, fs: float = 100.0, name: str = "", source: str = "",
                    required: tuple[str, ...] = ("acc",), units: dict[str, str] | None = None,
                    max_nan_s: float = 0.1, max_gap_s: float = 0.5, allow_gaps: bool = False,
                    t_start: float | None = None, t_end: float | None = None,
                    meta: dict[str, Any] | None = None, **gt: Any) -> Recording:
    """Clean, unit-check and resample raw streams into a :class:`Recording`.

    Parameters
    ----------
    streams : dict
        ``{"acc": Stream, "gyr": Stream | None, "mag": Stream | None}`` in source units.
    fs : float
        Output rate in Hz (default 100).
    name, source : str
        Copied to the recording.
    required : tuple of str
        Sensors that must be present (a missing one raises :class:`DataError`).
    units : dict
        Source units per sensor, e.g. ``{"acc": "g", "gyr": "deg/s"}``; canonical by default.
    max_nan_s, max_gap_s, allow_gaps
        See :func:`clean_stream`.
    t_start, t_end : float, optional
        Restrict the output grid to this interval.
    meta : dict, optional
        Extra provenance merged into ``Recording.meta``.
    **gt
        Ground-truth fields passed to :class:`Recording` (``gt_points``, ``gt_steps``,
        ``gt_distance``, ``origin_wgs84``, ``gt_closed_loop``).
    """
    check_unit_keys(units, source or None)
    units = dict(units or {})
    notes: list[str] = []
    gaps: list[tuple[float, float]] = []
    clean: dict[str, Stream] = {}
    rates: dict[str, float] = {}
    for sensor in ("acc", "gyr", "mag"):
        s = streams.get(sensor)
        if s is None:
            if sensor in required:
                raise DataError(source or None, f"required {_SENSOR_LABEL[sensor]} data are missing")
            continue
        c = clean_stream(s, sensor, max_nan_s=max_nan_s, max_gap_s=max_gap_s, allow_gaps=allow_gaps,
                         notes=notes, gaps=gaps)
        unit = units.get(sensor, {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}[sensor])
        x = convert_units(c.x, sensor, unit, c.path or None)
        check_units(x, sensor, c.path or source or None)
        clean[sensor] = Stream(t=c.t, x=x, path=c.path)
        rates[sensor] = float(1.0 / np.median(np.diff(c.t)))
    if not fs > 0:
        raise DataError(source or None, f"invalid output rate fs={fs}")
    t0 = max(s.t[0] for s in clean.values())
    t1 = min(s.t[-1] for s in clean.values())
    if t_start is not None:
        t0 = max(t0, float(t_start))
    if t_end is not None:
        t1 = min(t1, float(t_end))
    n = int(np.floor((t1 - t0) * fs + 1e-9)) + 1
    if n < 2:
        raise DataError(source or None, "the sensors do not overlap in time (no common interval)")
    grid = t0 + np.arange(n, dtype=np.float64) / fs
    out = {k: resample_linear(s.t, s.x, grid) for k, s in clean.items()}
    m: dict[str, Any] = {"native_rates_hz": rates, "repairs": notes, "gaps": gaps,
                         "interpolation": "linear", "units_in": {k: units.get(k, "canonical") for k in clean}}
    if meta:
        m.update(meta)
    return Recording(t=grid, fs=fs, acc=out["acc"], gyr=out.get("gyr"), mag=out.get("mag"), name=name,
                     source=source, meta=m, **gt)


def path_str(p: str | Path) -> str:
    """``str(p)`` -- helper for readers."""
    return str(p)
