"""Reader for phyphox CSV exports: a folder with Accelerometer.csv, Gyroscope.csv, Magnetometer.csv.

Each file has a quoted header such as ``"Time (s)","X (m/s^2)","Y (m/s^2)","Z (m/s^2)"`` and one
row per sample; the first column is seconds since the start of the experiment, common to all
files. The x, y, z columns are those the header names (any order); a header without a time in s or
without them is refused (Sensor Logger's ``time,seconds_elapsed,z,y,x`` under the same file names), and
so is phyphox's ``Linear Acceleration`` (gravity removed) as the accelerometer. Units are read from the header (``m/s^2`` or ``g``; ``rad/s`` or ``deg/s``; ``µT``/``uT``)
and converted; the unit checks of :mod:`src.imu.streams` still apply.
"""
from __future__ import annotations

import csv
import io
import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from src.imu.compressed import COMPRESSED_SUFFIXES, open_text
from src.imu.csvfile import _SAMPLE_ROWS, _check_last_line
from src.imu.recording import Recording
from src.imu.streams import Stream, build_recording, check_unit_keys
from src.utils.errors import DataError

__all__ = ["read_phyphox", "is_phyphox_dir", "PHYPHOX_FILES"]

PHYPHOX_FILES = {"acc": "Accelerometer.csv", "gyr": "Gyroscope.csv", "mag": "Magnetometer.csv"}

_UNIT_MAP = {
    "m/s^2": "m/s^2", "m/s²": "m/s^2", "g": "g",
    "rad/s": "rad/s", "deg/s": "deg/s", "°/s": "deg/s",
    "µt": "uT", "μt": "uT", "ut": "uT", "nt": "nT", "g_mag": "G",
}


def _find(root: Path, fname: str) -> Path | None:
    """``root/fname`` or its ``.xz``/``.gz``/``.bz2`` compressed version."""
    for suf in ("",) + COMPRESSED_SUFFIXES:
        if (root / (fname + suf)).is_file():
            return root / (fname + suf)
    return None


def is_phyphox_dir(path: str | Path) -> bool:
    """True if ``path`` is a folder holding phyphox's Accelerometer.csv (possibly compressed)."""
    p = Path(path)
    return p.is_dir() and _find(p, PHYPHOX_FILES["acc"]) is not None


_CELL = re.compile(r"^\s*(.*?)\s*(?:\(([^)]*)\))?\s*$")
_PHYPHOX_HEADER = '"Time (s)","X (m/s^2)","Y (m/s^2)","Z (m/s^2)"'


def _header_columns(path: Path, header: list[str], first: str, sensor: str) -> tuple[tuple[int, int, int, int], str | None]:
    """The time, x, y and z columns a phyphox header names, and the x column's unit.

    phyphox writes ``"Time (s)"`` first, then ``X (..)``, ``Y (..)``, ``Z (..)`` (or ``Acceleration x (..)``,
    ``Gyroscope x (..)``, ``Magnetic field x (..)``; an ``Absolute ..`` column may follow): the axes are read
    by the name's last word, in any order. A header whose first column is not in s, or without one x, one y and
    one z column is no phyphox export (e.g. Sensor Logger's ``time,seconds_elapsed,z,y,x``, time in ns,
    under the same file names): a :class:`DataError`, never columns 1-3 taken blindly. So is phyphox's
    ``Linear Acceleration`` (gravity removed) as the accelerometer.
    """
    shown = first.strip()
    shown = shown if len(shown) <= 80 else shown[:77] + "..."
    cells = [_CELL.match(c).groups() for c in header]
    names = [(n or "").strip().lower() for n, _ in cells]
    units = [(u or "").strip() for _, u in cells]
    not_phyphox = f"header {shown!r} is not a phyphox export's (e.g. {_PHYPHOX_HEADER})"
    other = ("; a Sensor Logger export (time in ns)? read its TotalAcceleration.csv as a CSV with time_unit=ns"
             if "seconds_elapsed" in names else "")
    if units[0].lower() != "s":   # phyphox names it "Time (s)" (a translated name is kept, its unit is not)
        raise DataError(path, f"{not_phyphox}: its first column is not a time in s{other}")
    axes: dict[str, list[int]] = {"x": [], "y": [], "z": []}
    for i, n in enumerate(names[1:], start=1):
        words = n.split()
        if words and words[-1] in axes:
            axes[words[-1]].append(i)
    if any(len(c) != 1 for c in axes.values()):
        bad = ", ".join(f"{len(c)} {a} columns" for a, c in axes.items() if len(c) != 1)
        raise DataError(path, f"{not_phyphox}: it names {bad} (one each expected){other}")
    col = (axes["x"][0], axes["y"][0], axes["z"][0])
    if sensor == "acc" and ("linear" in names[col[0]] or "without g" in header[col[0]].lower()):
        raise DataError(path, f"column {header[col[0]].strip()!r}: linear acceleration, gravity removed (phyphox's "
                              "'Acceleration (without g)'); step detection and the attitude need gravity",
                        "phyphox's 'Acceleration with g' experiment (its Accelerometer.csv: \"Acceleration x (m/s^2)\"...)")
    if len({units[c] for c in col}) != 1:
        raise DataError(path, f"header {shown!r}: the x, y, z columns give different units")
    return (0,) + col, units[col[0]] or None


def _read_csv_3axis(path: Path, sensor: str) -> tuple[Stream, str | None]:
    """Time and x, y, z columns of one phyphox CSV, and the unit its header gives.

    The columns are those the header names (:func:`_header_columns`). phyphox writes no line end after the
    last row, so a file cut mid-line is recognised by its last row lacking the number format of the others
    (:func:`src.imu.csvfile._check_last_line`).
    """
    try:
        with open_text(path, encoding="utf-8-sig") as f:
            text = f.read()
    except OSError as e:
        raise DataError(path, f"cannot read: {e}")
    nl = text.find("\n")
    first = text if nl < 0 else text[:nl + 1]
    delim = "\t" if first.count("\t") > first.count(",") else ("," if "," in first else ";")
    header = next(csv.reader([first], delimiter=delim))
    if len(header) < 4:
        raise DataError(path, f"expected 4 columns (time, x, y, z), header has {len(header)}: {first.strip()!r}")
    usecols, u = _header_columns(path, header, first, sensor)
    unit = None
    if u is not None:
        key = u.lower()
        if sensor == "mag" and key == "g":
            key = "g_mag"
        unit = _UNIT_MAP.get(key, u)
    if nl >= 0 and not text.endswith("\n"):
        body = text[nl + 1:].split("\n")
        if len(body) >= 2 and body[-1].strip():
            _check_last_line(path, len(body) + 1, body[-1], body[:-1][:_SAMPLE_ROWS] + body[-2:-1], delim)
    try:
        with warnings.catch_warnings():  # a header-only file: "input contained no data", said below
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(io.StringIO(text), delimiter=delim, skiprows=1, usecols=usecols, ndmin=2)
    except ValueError as e:
        raise DataError(path, f"malformed numeric data: {e}")
    if data.shape[0] == 0:
        raise DataError(path, "no data rows (the file has a header only)")
    if data.shape[0] < 2:
        raise DataError(path, f"only {data.shape[0]} data rows")
    return Stream(t=data[:, 0], x=data[:, 1:4], path=str(path)), unit


def read_phyphox(path: str | Path, *, fs: float = 100.0, required: tuple[str, ...] = ("acc", "gyr", "mag"),
                 max_gap_s: float = 0.5, allow_gaps: bool = False, max_nan_s: float = 0.1,
                 name: str | None = None, gt_steps: int | None = None, gt_distance: float | None = None,
                 gt_closed_loop: bool = False, units: dict[str, str] | None = None) -> Recording:
    """Read a phyphox export folder into a :class:`Recording`.

    Parameters
    ----------
    path : path
        Folder with ``Accelerometer.csv`` (+ ``Gyroscope.csv``, ``Magnetometer.csv``).
    fs : float
        Output rate, Hz.
    required : tuple of str
        Sensors that must be present; a missing file raises :class:`DataError` naming it.
    gt_steps, gt_distance, gt_closed_loop : optional
        Known ground truth (phyphox files carry none), e.g. from the dataset README.
    units : dict, optional
        Override the units read from the headers.
    """
    root = Path(path)
    if root.is_file():
        raise DataError(root, "is a file, not a phyphox export folder")
    if not root.is_dir():
        raise DataError(root, "phyphox export folder not found")
    check_unit_keys(units, root)
    streams: dict[str, Stream | None] = {}
    hdr_units: dict[str, str] = {}
    for sensor, fname in PHYPHOX_FILES.items():
        fp = _find(root, fname) or root / fname
        if not fp.is_file():
            if sensor in required:
                raise DataError(fp, f"missing {fname} in the phyphox export")
            streams[sensor] = None
            continue
        streams[sensor], u = _read_csv_3axis(fp, sensor)
        if u is not None:
            hdr_units[sensor] = u
    units_all: dict[str, Any] = {**hdr_units, **(units or {})}
    for k in list(units_all):
        if streams.get(k) is None:
            units_all.pop(k)
    gt: dict[str, Any] = {"gt_closed_loop": bool(gt_closed_loop)}
    if gt_steps is not None:
        gt["gt_steps"] = int(gt_steps)
    if gt_distance is not None:
        gt["gt_distance"] = float(gt_distance)
    return build_recording(streams, fs=fs, name=name or root.name, source=str(root), required=required,
                           units=units_all, max_nan_s=max_nan_s, max_gap_s=max_gap_s, allow_gaps=allow_gaps,
                           meta={"reader": "phyphox"}, **gt)
