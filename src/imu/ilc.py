"""Reader for Indoor Location Competition 2.0 (Microsoft Research, 2020) path files.

Format: ``#`` header lines (``startTime:<unix ms>``, site/floor names, phone, sensor names), then one
reading a line, tab-separated, ``unix_time_ms  TYPE_...  values...``:

========================================  ===========================================================
``TYPE_ACCELEROMETER``                    x, y, z (m/s^2, gravity included), accuracy
``TYPE_GYROSCOPE``                        x, y, z (rad/s), accuracy
``TYPE_MAGNETIC_FIELD``                   x, y, z (uT), accuracy
``TYPE_*_UNCALIBRATED``                   x, y, z, then Android's bias estimate bx, by, bz
``TYPE_ROTATION_VECTOR``                  x, y, z of the phone's own orientation (device -> ENU)
``TYPE_WAYPOINT``                         x, y (m) of a surveyed point in the floor plan's frame
others (WiFi, beacons, ...)               ignored
========================================  ===========================================================

The calibrated streams are used; a sensor that has only its ``_UNCALIBRATED`` variant (or
``uncalibrated=True``) uses ``value - bias``, which is what Android's calibrated stream reports.
Times become seconds since ``startTime`` (else the first line); ``meta["unix_t0_ms"]`` keeps the
origin. ``gt_points`` are the waypoints ``[t, x, y]`` in the floor plan's frame
(``meta["gt_frame"] = "floor_plan"``); ``phone_orientation`` the rotation vector.

Heading frame: the floor plan's x/y axes are NOT guaranteed to point east/north. An absolute
magnetic heading therefore assumes the plan is north-up (as the competition's baseline PDR does);
``heading_mode=gt_segment`` instead rotates the heading so that the first waypoint segment
matches (see :func:`src.pdr.pipeline.heading_offset`). ``python -m src.pdr recording=FOLDER``
reports both.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from src.imu.compressed import open_text, strip_compression_suffix
from src.utils.geo import polyline_length
from src.imu.recording import Recording
from src.imu.streams import Stream, build_recording
from src.utils.errors import DataError

__all__ = ["read_ilc", "is_ilc_file"]

_TYPES = {"TYPE_ACCELEROMETER": "acc", "TYPE_GYROSCOPE": "gyr", "TYPE_MAGNETIC_FIELD": "mag"}


def is_ilc_file(path: str | Path) -> bool:
    """True if the first lines look like an ILC 2.0 path file (tab-separated ``TYPE_`` lines)."""
    try:
        with open_text(path) as f:
            for _ in range(60):
                line = f.readline()
                if not line:
                    break
                parts = line.split("\t")
                if len(parts) >= 3 and parts[1].startswith("TYPE_") and parts[0].strip().isdigit():
                    return True
    except (OSError, DataError):
        return False
    return False


def read_ilc(path: str | Path, *, fs: float = 100.0, required: tuple[str, ...] = ("acc", "gyr", "mag"),
             uncalibrated: bool = False, max_gap_s: float = 0.5, allow_gaps: bool = False,
             max_nan_s: float = 0.1, name: str | None = None, gt_steps: int | None = None,
             gt_distance: float | None = None, units: dict[str, str] | None = None) -> Recording:
    """Read an ILC 2.0 path file (plain or ``.xz``/``.gz``/``.bz2``) into a :class:`Recording`.

    Parameters
    ----------
    path : path
        ``<site>_<floor>_<path id>.txt[.xz]``.
    fs : float
        Output rate (linear interpolation, see :mod:`src.imu.streams`).
    uncalibrated : bool
        Use the ``_UNCALIBRATED`` streams (minus Android's bias estimate) even when calibrated
        ones exist.
    gt_steps, gt_distance : optional
        Ground truth to attach; by default ``gt_distance`` is the waypoint polyline length.
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(path, "is a folder, not an ILC 2.0 path file")
    if not path.is_file():
        raise DataError(path, "file not found")
    t0_ms: float | None = None
    cal: dict[str, list[list[float]]] = {"acc": [], "gyr": [], "mag": []}
    unc: dict[str, list[list[float]]] = {"acc": [], "gyr": [], "mag": []}
    rot: list[list[float]] = []
    way: list[list[float]] = []
    header: dict[str, str] = {}
    last = "\n"
    with open_text(path) as f:
        for lineno, line in enumerate(f, 1):
            last = line
            if line.startswith("#"):
                for tok in line[1:].strip().split("\t"):
                    if ":" in tok:
                        k, v = tok.split(":", 1)
                        header.setdefault(k.strip(), v.strip())
                continue
            p = line.rstrip("\r\n").split("\t")
            if len(p) < 3:
                continue
            kind = p[1]
            try:
                if kind in _TYPES:
                    cal[_TYPES[kind]].append([float(p[0]), float(p[2]), float(p[3]), float(p[4])])
                elif kind.endswith("_UNCALIBRATED") and kind[: -len("_UNCALIBRATED")] in _TYPES:
                    s = _TYPES[kind[: -len("_UNCALIBRATED")]]
                    if len(p) < 8:  # a missing bias must not be read as zero (raw values pass as calibrated)
                        raise DataError(path, f"line {lineno}: {kind}: uncalibrated line has {len(p) - 2} of the 6 "
                                              "values x, y, z, bias x, y, z")
                    v = [float(x) for x in p[2:8]]
                    unc[s].append([float(p[0])] + [v[i] - v[3 + i] for i in range(3)])
                elif kind == "TYPE_ROTATION_VECTOR":
                    rot.append([float(p[0]), float(p[2]), float(p[3]), float(p[4])])
                elif kind == "TYPE_WAYPOINT":
                    w = [float(p[0]), float(p[2]), float(p[3])]
                    for field, i, x in zip(("time", "x", "y"), (0, 2, 3), w):
                        if not np.isfinite(x):  # NaN would pass the time sort and poison the GT errors
                            raise DataError(path, f"line {lineno}: malformed {kind} line: {field} is "
                                                  f"{p[i].strip()!r}, not a finite number")
                    way.append(w)
            except DataError:
                raise
            except (ValueError, IndexError):
                raise DataError(path, f"line {lineno}: malformed {kind} line {line.strip()[:60]!r}")
    if not last.endswith("\n"):
        raise DataError(path, f"the file ends in the middle of a line ({last[:40].strip()!r}...): truncated")
    if not any(cal.values()) and not any(unc.values()):
        raise DataError(path, "no TYPE_ACCELEROMETER/GYROSCOPE/MAGNETIC_FIELD lines", "an ILC 2.0 path file")
    if "startTime" in header and header["startTime"].isdigit():
        t0_ms = float(header["startTime"])
    else:
        firsts = [r[0][0] for r in list(cal.values()) + list(unc.values()) if r]
        t0_ms = min(firsts)
    used: dict[str, str] = {}
    streams: dict[str, Stream | None] = {}
    for s in ("acc", "gyr", "mag"):
        rows = unc[s] if (uncalibrated and unc[s]) or not cal[s] else cal[s]
        if not rows:  # sensor absent from the file: no streams_used entry
            streams[s] = None
            continue
        used[s] = "uncalibrated" if rows is unc[s] else "calibrated"
        a = np.asarray(rows, dtype=np.float64)
        streams[s] = Stream(t=(a[:, 0] - t0_ms) / 1000.0, x=a[:, 1:4], path=str(path))
    gt: dict[str, Any] = {}
    if way:
        w = np.asarray(way, dtype=np.float64)
        w[:, 0] = (w[:, 0] - t0_ms) / 1000.0
        w = w[np.argsort(w[:, 0], kind="stable")]
        gt["gt_points"] = w
        gt["gt_distance"] = polyline_length(w[:, 1:3]) if gt_distance is None else float(gt_distance)
    elif gt_distance is not None:
        gt["gt_distance"] = float(gt_distance)
    if gt_steps is not None:
        gt["gt_steps"] = int(gt_steps)
    meta = {"reader": "ilc", "unix_t0_ms": t0_ms, "streams_used": used, "gt_frame": "floor_plan",
            "site": header.get("SiteName") or header.get("SiteID"), "floor": header.get("FloorName")}
    rec = build_recording(streams, fs=fs, name=name or strip_compression_suffix(path).stem, source=str(path),
                          required=required, units=units, max_nan_s=max_nan_s, max_gap_s=max_gap_s,
                          allow_gaps=allow_gaps, meta=meta, **gt)
    if len(rot) >= 2:
        r = np.asarray(rot, dtype=np.float64)
        r = r[np.argsort(r[:, 0], kind="stable")]  # time order (the phone heading is interpolated in time)
        xyz = r[:, 1:4]
        wq = np.sqrt(np.clip(1.0 - np.sum(xyz ** 2, axis=1), 0.0, None))
        q = np.column_stack([wq, xyz])
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        rec.phone_orientation = np.column_stack([(r[:, 0] - t0_ms) / 1000.0, q])
    return rec
