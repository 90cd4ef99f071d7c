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
    * a sensor that starts more than ``max_gap_s`` after the others or ends more than ``max_gap_s``
      before them (the recording is the span all sensors cover: the others' data outside it would be
      lost) unless ``allow_gaps=True`` (then the cut is listed in ``meta["repairs"]`` and warned about);
    * an accelerometer without gravity (linear acceleration: its moving mean is ~0; no unit fixes it);
    * an output grid of more than :data:`MAX_GRID_SAMPLES` samples (time stamps in ns or ms read as s);
    * units that do not look like canonical ones when no unit is declared (acceleration in g,
      angular rate in deg/s, magnetic field in nT, gauss or mG). Declare the unit (``acc_unit="g"``,
      ``gyr_unit="deg/s"``, ``mag_unit="nT"``) to have it converted. A declared gyroscope or
      magnetometer unit (an option or the file's header) is trusted: implausible values are a warning,
      impossible ones (a gyroscope beyond 40 rad/s, a field median outside 1..1000 uT) still an error.

Warnings (``Recording.meta["warnings"]``, also logged): a declared unit whose data look implausible,
a sensor's start or end cut under ``allow_gaps``.

Resampling
    All sensors are linearly interpolated (``numpy.interp`` per axis) onto one uniform grid
    ``t[k] = t0 + k / fs`` covering the interval where every present sensor has data
    (``t0`` = latest first sample, end = earliest last sample; sensors that start or end more than
    ``max_gap_s`` apart are refused, see above). The default rate is 100 Hz.
    Linear interpolation is exact for the piecewise-linear signal between samples, does not
    overshoot, and is what "time alignment" of asynchronous phone sensors usually means; it
    mildly low-passes when upsampling (e.g. 50 Hz ACCE/MAGN -> 100 Hz in the IPIN logs).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from src.imu.recording import Recording
from src.utils.errors import DataError

log = logging.getLogger(__name__)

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
            med = float(np.median(dt))
            if med > max_gap_s:   # most samples are a "gap" apart: no gap to interpolate across, a wrong time unit
                raise DataError(path, f"{label} has a gap of {dt[k]:.3f} s after t={t[k]:.3f} s, and its samples' "
                                      f"median spacing of {med:g} s is over max_gap_s={max_gap_s} s too: no sensor "
                                      "rate; are the time stamps in seconds?")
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


#: 99.5th percentile of |w| (rad/s) above which gyroscope data are refused (~1000 deg/s; phones saturate at
#: ~35 rad/s and people do not spin their phone at that rate for long)
GYR_P995_MAX = 17.5
#: median |w| (rad/s) of a moving phone at least: a still phone's noise is ~0.005 rad/s, the walks of data/imu
#: have medians of 0.22 rad/s and more (the x-io board, mostly at rest: 0.018). Data are said to look like
#: deg/s only when, read as deg/s, their median is above it (rad/s data x1.6 read as deg/s: 0.007 rad/s)
GYR_MEDIAN_MIN = 0.01
#: median |m| (uT) above which magnetometer data are refused: Earth's field is 22..66 uT; indoor disturbances
#: reach a few hundred uT but not for a whole walk (the medians of data/imu's IPIN, ILC, phyphox and x-io
#: recordings: 28..58 uT); data in mG have medians of 220..660
MAG_MEDIAN_MAX = 150.0
#: median |m| (uT) below which magnetometer data are refused (gauss data: 0.22..0.66)
MAG_MEDIAN_MIN = 5.0
#: hard limits kept for a DECLARED unit too (no phone sensor reads beyond them, so a declared unit is wrong):
#: gyroscope 99.5th percentile |w| (rad/s; phone gyroscopes saturate at ~35 rad/s), magnetometer median |m| (uT)
GYR_DECLARED_MAX = 40.0
MAG_DECLARED_RANGE = (1.0, 1000.0)

_CANONICAL = {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}

#: samples over which the accelerometer's steady part (gravity, in the phone's frame) is averaged
_STEADY_WINDOW = 400
#: an accelerometer whose steady part is below this fraction of its median |a| has no gravity in it
#: (linear acceleration: a mean of ~0). With gravity the ratio is ~1 (0.99..1.3 on every recording of data/imu;
#: a phone swung +-45 degrees still ~0.7); a 1 s moving average removed from a walk: 0.03
GRAVITY_FREE_RATIO = 0.3
#: most samples the output grid of :func:`build_recording` may have (2e7: 55 h at 100 Hz, 1.4 GB of arrays);
#: more means time stamps in another unit than s (ns read as s: centuries), not a walk
MAX_GRID_SAMPLES = 20_000_000


def _steady_norm(x: np.ndarray) -> float:
    """Median norm of the moving mean (over :data:`_STEADY_WINDOW` samples, at most all) of ``x``: the
    part of an accelerometer that does not average out, gravity."""
    x = np.asarray(x, dtype=np.float64)
    w = min(x.shape[0], _STEADY_WINDOW)
    if w < 1:
        return 0.0
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    return float(np.median(np.linalg.norm((c[w:] - c[:-w]) / w, axis=1)))


def _loader_hint(sensor: str, unit: str | None) -> str:
    """A reader's advice for data in ``unit`` (None: no unit fits; say how to keep them)."""
    if unit is None:
        return f"if they are {_CANONICAL[sensor]}, pass {sensor}_unit={_CANONICAL[sensor]!r} to keep them"
    return f"pass {sensor}_unit={unit!r} to convert"


def check_units(x: np.ndarray, sensor: str, path: str | None = None, *, declared: str | None = None,
                hint: Callable[[str, str | None], str] | None = None,
                mag_max_ut: float = MAG_MEDIAN_MAX) -> str | None:
    """Raise :class:`DataError` if canonical-unit data do not look like canonical units.

    Heuristics (documented limits):

    * accelerometer: the median norm must be 5..15 m/s^2 (gravity dominates any phone
      recording). A median near 1 means the data are in g. Checked for a declared unit too: no
      unit makes a phone on Earth read 1 m/s^2. Data whose moving mean (over 400 samples) has a
      median norm under 0.3 of the median norm have no gravity at all (linear acceleration, "without
      g"): refused as such, whatever the unit, rather than offered acc_unit='g'.
    * gyroscope: the 99.5th percentile of the norm must be below 17.5 rad/s (~1000 deg/s; phones
      saturate at 35 rad/s and people do not spin their phone at that rate for long). Larger
      values are said to mean deg/s only when, read as deg/s, they are a moving phone's (99.5th
      percentile at most 17.5 rad/s, median at least :data:`GYR_MEDIAN_MIN`); otherwise no unit is
      offered. Slow deg/s data can pass undetected -- declare the unit.
    * magnetometer: the median norm must be 5..``mag_max_ut`` uT (default 150: Earth 22-66 uT,
      indoor disturbances a few hundred, not for a whole walk). Values ~20 000+ mean nT, ~0.2-0.7
      gauss, ~220-660 mG (each offered only when the conversion gives a plausible field).

    Parameters
    ----------
    x : (n, 3) ndarray
        Data already converted to the canonical unit.
    sensor : {"acc", "gyr", "mag"}
    path : str, optional
        Named in the error.
    declared : str, optional
        The unit the user or the file's header declared for the data. The gyroscope and magnetometer
        guesses are then skipped: what they would refuse is returned as a warning.
    hint : callable, optional
        ``hint(sensor, unit)`` -> the advice for data that look like ``unit`` (``None``: no unit fits);
        default the readers' options (``pass gyr_unit='deg/s' to convert``).
    mag_max_ut : float
        Largest plausible median field, uT.

    Returns
    -------
    str or None
        The warning for a declared unit whose data look implausible, else None.
    """
    hint = hint or _loader_hint
    canon = _CANONICAL[sensor]
    norm = np.linalg.norm(x, axis=1)

    def expected(unit: str | None) -> str:
        return f"{canon} ({hint(sensor, unit)})"

    if sensor == "acc":
        med = float(np.median(norm))
        steady = _steady_norm(x)
        if steady < GRAVITY_FREE_RATIO * med:
            conv = f" (converted from {declared})" if declared not in (None, canon) else ""
            raise DataError(path, f"accelerometer median |a| = {med:.3f} m/s^2{conv} "
                                  f"but its mean over {min(len(x), _STEADY_WINDOW)} samples only {steady:.3f}: gravity "
                                  "seems removed (linear acceleration, 'without g'); no unit option adds it back",
                            "the accelerometer with gravity (phyphox 'Acceleration (with g)', Sensor Logger "
                            "TotalAcceleration, Android TYPE_ACCELEROMETER)")
        if 0.5 <= med <= 2.0:
            said = "" if declared is None else f", though the unit {declared!r} was declared"
            raise DataError(path, f"accelerometer median |a| = {med:.3f}: data look like g, not m/s^2{said}", expected("g"))
        if not 5.0 <= med <= 15.0:
            raise DataError(path, f"accelerometer median |a| = {med:.3f} m/s^2 is not near gravity (9.81)")
        return None
    problem, unit = "", None
    if sensor == "gyr":
        p = float(np.percentile(norm, 99.5))
        if p > GYR_P995_MAX:
            p_deg, med_deg = np.radians(p), np.radians(float(np.median(norm)))
            if declared is None and p_deg <= GYR_P995_MAX and med_deg >= GYR_MEDIAN_MIN:
                problem, unit = f"gyroscope 99.5th percentile |w| = {p:.1f}: data look like deg/s, not rad/s", "deg/s"
            elif declared is None:
                problem = (f"gyroscope 99.5th percentile |w| = {p:.1f} rad/s is above {GYR_P995_MAX:g} rad/s, and read "
                           f"as deg/s the data would be a phone " + ("at rest" if med_deg < GYR_MEDIAN_MIN else
                                                                      "spinning faster still")
                           + f" (median {med_deg:.2g} rad/s, 99.5th percentile {p_deg:.3g} rad/s): no unit fits")
            else:
                problem = f"gyroscope 99.5th percentile |w| = {p:.1f} rad/s is above {GYR_P995_MAX:g} rad/s (~1000 deg/s)"
                if p > GYR_DECLARED_MAX:   # beyond any phone gyroscope's range: the declared unit is wrong
                    raise DataError(path, f"{problem} and above {GYR_DECLARED_MAX:g} rad/s, beyond any phone "
                                          f"gyroscope's range, though the unit {declared!r} was declared",
                                    "check the declared gyroscope unit")
    elif sensor == "mag":
        med = float(np.median(norm))
        m_s = f"{med:.0f}" if med >= 100 else f"{med:.3g}"
        if not MAG_MEDIAN_MIN <= med <= mag_max_ut:
            problem = (f"magnetometer median |m| = {m_s} uT is implausible (Earth's field: 22..66 uT, a whole "
                       f"recording's median at most {mag_max_ut:g})")
            if declared is None:
                for u, what in (("nT", "nT"), ("G", "gauss"), ("mG", "mG")):
                    if MAG_MEDIAN_MIN <= med * MAG_UNITS[u] <= mag_max_ut:
                        problem, unit = f"magnetometer median |m| = {m_s}: data look like {what}, not uT", u
                        break
        if declared is not None and not MAG_DECLARED_RANGE[0] <= med <= MAG_DECLARED_RANGE[1]:
            raise DataError(path, f"magnetometer median |m| = {m_s} uT is outside {MAG_DECLARED_RANGE[0]:g}.."
                                  f"{MAG_DECLARED_RANGE[1]:g} uT, though the unit {declared!r} was declared",
                            "check the declared magnetometer unit")
    if not problem:
        return None
    if declared is not None:
        return (f"{path + ': ' if path else ''}{problem}; kept, as the {_SENSOR_LABEL[sensor]} unit {declared!r} "
                "was declared")
    raise DataError(path, problem, expected(unit))


def resample_linear(t_src: np.ndarray, x_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Linear interpolation of (n, 3) ``x_src`` sampled at ``t_src`` onto ``t_dst``."""
    out = np.empty((t_dst.shape[0], x_src.shape[1]), dtype=np.float64)
    for j in range(x_src.shape[1]):
        out[:, j] = np.interp(t_dst, t_src, x_src[:, j])
    return out


def _check_common_span(clean: dict[str, Stream], source: str, max_gap_s: float, allow_gaps: bool,
                       t_start: float | None, t_end: float | None, notes: list[str], warns: list[str]) -> None:
    """Refuse (or, with ``allow_gaps``, note and warn about) a sensor that starts later or ends earlier
    than the others by more than ``max_gap_s``: the recording is the span every sensor covers, so the
    others' data outside it would be lost without a word (a magnetometer that stopped half-way halved
    the walk). The same bound as an interior gap."""
    if len(clean) < 2:
        return
    lo = -np.inf if t_start is None else float(t_start)
    hi = np.inf if t_end is None else float(t_end)
    first = {k: float(s.t[0]) for k, s in clean.items()}
    last = {k: float(s.t[-1]) for k, s in clean.items()}
    late = max(first, key=first.__getitem__)
    early = min(last, key=last.__getitem__)
    cuts = ((late, "first", min(first[late], hi) - max(min(first.values()), lo),
             f"starts at t={first[late]:.3f} s, {first[late] - min(first.values()):.2f} s after the other sensors"),
            (early, "last", min(max(last.values()), hi) - max(last[early], lo),
             f"ends at t={last[early]:.3f} s, {max(last.values()) - last[early]:.2f} s before the other sensors"))
    for sensor, part, lost, problem in cuts:
        if not lost > max_gap_s:
            continue
        problem = f"{_SENSOR_LABEL[sensor]} {problem}"
        path = clean[sensor].path or source or None
        if not allow_gaps:
            raise DataError(path, f"{problem}: the recording would lose its {part} {lost:.2f} s (max {max_gap_s} s; "
                                  "pass allow_gaps=True to keep the span all sensors cover)")
        notes.append(f"{problem}: cut the recording's {part} {lost:.2f} s (allow_gaps)")
        warns.append(f"{path + ': ' if path else ''}{problem}: the recording's {part} {lost:.2f} s are cut "
                     "(allow_gaps keeps the span all sensors cover)")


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
    warns: list[str] = []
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
        unit = units.get(sensor, _CANONICAL[sensor])
        x = convert_units(c.x, sensor, unit, c.path or None)
        w = check_units(x, sensor, c.path or source or None, declared=units.get(sensor))
        if w:
            warns.append(w)
        clean[sensor] = Stream(t=c.t, x=x, path=c.path)
        rates[sensor] = float(1.0 / np.median(np.diff(c.t)))
    if not fs > 0:
        raise DataError(source or None, f"invalid output rate fs={fs}")
    _check_common_span(clean, source, max_gap_s, allow_gaps, t_start, t_end, notes, warns)
    t0 = max(s.t[0] for s in clean.values())
    t1 = min(s.t[-1] for s in clean.values())
    if t_start is not None:
        t0 = max(t0, float(t_start))
    if t_end is not None:
        t1 = min(t1, float(t_end))
    span = (t1 - t0) * fs
    if span >= MAX_GRID_SAMPLES:
        raise DataError(source or None, f"the recording would span {t1 - t0:.6g} s ({(t1 - t0) / 86400:.3g} days), "
                                        f"{span:.3g} samples at {fs:g} Hz (at most {MAX_GRID_SAMPLES:.3g}): are the "
                                        "time stamps in seconds? (ms / us / ns read as s)")
    n = int(np.floor(span + 1e-9)) + 1
    if n < 2:
        raise DataError(source or None, "the sensors do not overlap in time (no common interval)")
    grid = t0 + np.arange(n, dtype=np.float64) / fs
    out = {k: resample_linear(s.t, s.x, grid) for k, s in clean.items()}
    m: dict[str, Any] = {"native_rates_hz": rates, "repairs": notes, "gaps": gaps,
                         "interpolation": "linear", "units_in": {k: units.get(k, "canonical") for k in clean}}
    if meta:
        m.update(meta)
    if warns or m.get("warnings"):   # the reader's own warnings (meta["warnings"]) first, all logged
        warns = list(m.get("warnings", [])) + warns
        m["warnings"] = warns
        for w in warns:
            log.warning(w)
    return Recording(t=grid, fs=fs, acc=out["acc"], gyr=out.get("gyr"), mag=out.get("mag"), name=name,
                     source=source, meta=m, **gt)


def path_str(p: str | Path) -> str:
    """``str(p)`` -- helper for readers."""
    return str(p)
