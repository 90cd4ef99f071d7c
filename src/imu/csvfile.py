"""Generic CSV reader with a configurable column map and time unit, plus presets.

A column map names, for each of ``t``, ``acc``, ``gyr``, ``mag``, either a column index or a
header name (three of them for a vector sensor)::

    CsvLayout(t=0, acc=(1, 2, 3), time_unit="ns")                    # Oxford step-counter traces
    CsvLayout(t="Time (s)", gyr=("Gyroscope X (deg/s)", ...), ...)  # by header name

Presets (:data:`PRESETS`):

``oxford``
    Oxford step-counter validation traces: no header, ``timestamp_ns, ax, ay, az, steps_alg,
    steps_gt, steps_hw``; accelerometer only (m/s^2). ``gt_steps`` = the ground-truth column of
    the last row.
``xio``
    x-io Fusion's ``sensor_data.csv``: header, ``time_s, gyr xyz (deg/s), acc xyz (g), mag xyz (uT)``.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence, Union

import numpy as np

from src.imu.compressed import open_text, strip_compression_suffix
from src.imu.recording import Recording
from src.imu.streams import Stream, build_recording
from src.utils.errors import DataError

__all__ = ["CsvLayout", "PRESETS", "read_csv", "detect_csv_preset", "TIME_UNITS"]

Col = Union[int, str]
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


@dataclass(frozen=True)
class CsvLayout:
    """Column map and units of a sensor CSV.

    Attributes
    ----------
    t : int or str
        Time column (index or header name).
    acc, gyr, mag : tuple of 3 columns or None
        Vector sensor columns.
    time_unit : {"s", "ms", "us", "ns"}
        Unit of the time column.
    units : dict
        Source units per sensor, e.g. ``{"acc": "g", "gyr": "deg/s"}`` (default canonical).
    gt_steps_col : int or str or None
        Column with the cumulative ground-truth step count; the last row's value is ``gt_steps``.
    header : bool or None
        Whether the first row is a header; None = detect (first row not numeric).
    delimiter : str or None
        None = detect among ``,`` ``;`` tab.
    """

    t: Col = 0
    acc: tuple[Col, Col, Col] | None = (1, 2, 3)
    gyr: tuple[Col, Col, Col] | None = None
    mag: tuple[Col, Col, Col] | None = None
    time_unit: str = "s"
    units: dict[str, str] = field(default_factory=dict)
    gt_steps_col: Col | None = None
    header: bool | None = None
    delimiter: str | None = None


PRESETS: dict[str, CsvLayout] = {
    "oxford": CsvLayout(t=0, acc=(1, 2, 3), time_unit="ns", gt_steps_col=5, header=False, delimiter=","),
    "xio": CsvLayout(t=0, gyr=(1, 2, 3), acc=(4, 5, 6), mag=(7, 8, 9), time_unit="s",
                     units={"acc": "g", "gyr": "deg/s", "mag": "uT"}, header=True, delimiter=","),
}


def _sniff(path: Path) -> tuple[str, list[str], bool]:
    with open_text(path, encoding="utf-8-sig") as f:
        first = f.readline()
    if not first.strip():
        raise DataError(path, "empty CSV file")
    delim = max([",", ";", "\t"], key=first.count)
    toks = [x.strip().strip('"') for x in first.rstrip("\r\n").split(delim)]
    try:
        [float(x) for x in toks if x != ""]
        is_header = False
    except ValueError:
        is_header = True
    return delim, toks, is_header


def detect_csv_preset(path: str | Path) -> str | None:
    """Name of the matching preset (``"oxford"``/``"xio"``) or None."""
    path = Path(path)
    try:
        delim, toks, is_header = _sniff(path)
    except (OSError, DataError):
        return None
    if is_header:
        low = [t.lower() for t in toks]
        if len(low) >= 10 and "gyroscope x (deg/s)" in low[1] and "accelerometer x (g)" in low[4]:
            return "xio"
        if sum(1 for t in low if t.startswith(("gyroscope ", "accelerometer ", "magnetometer "))) >= 2:
            return "xio"  # x-io style names but not the full layout: read_csv names what is missing
        return None
    if len(toks) == 7 and delim == ",":
        try:
            t0 = float(toks[0])
        except ValueError:
            return None
        if t0 > 1e9 and float(toks[0]).is_integer():  # nanosecond time stamps
            return "oxford"
    return None


def _not_another_format(path: Path) -> None:
    """One clear line when a GetSensorData or ILC file is read as CSV (``format=csv``)."""
    from src.imu.ilc import is_ilc_file
    from src.imu.ipin import is_ipin_file

    if is_ipin_file(path):
        raise DataError(path, "this is an IPIN GetSensorData logfile, not a CSV; use format=ipin (or auto)")
    if is_ilc_file(path):
        raise DataError(path, "this is an ILC 2.0 path file, not a CSV; use format=ilc (or auto)")


_XIO_COLUMNS = ["Time (s)"] + [f"{s} {a} ({u})" for s, u in (("Gyroscope", "deg/s"), ("Accelerometer", "g"),
                                                                  ("Magnetometer", "uT")) for a in "XYZ"]


def _check_xio_header(path: Path, toks: list[str]) -> None:
    """x-io Fusion CSV: one line naming the missing columns when the header is not the full layout."""
    low = [t.strip().lower() for t in toks]
    missing = [c for c in _XIO_COLUMNS if not any(t.startswith(c.lower().split(" (")[0]) for t in low)]
    if missing or len(toks) < len(_XIO_COLUMNS):
        raise DataError(path, f"x-io CSV has {len(toks)} of its {len(_XIO_COLUMNS)} columns; missing "
                              f"{', '.join(missing) or 'trailing columns'}", ", ".join(_XIO_COLUMNS))


def _resolve(col: Col, names: list[str] | None, path: Path) -> int:
    if isinstance(col, (int, np.integer)):
        return int(col)
    if names is None:
        raise DataError(path, f"column {col!r} given by name but the file has no header")
    low = [n.lower() for n in names]
    if str(col).lower() not in low:
        raise DataError(path, f"no column named {col!r}", f"one of {names}")
    return low.index(str(col).lower())


def read_csv(path: str | Path, layout: CsvLayout | str | None = None, *, fs: float = 100.0,
             required: tuple[str, ...] = ("acc",), max_gap_s: float = 0.5, allow_gaps: bool = False,
             max_nan_s: float = 0.1, name: str | None = None, gt_steps: int | None = None,
             gt_distance: float | None = None, gt_closed_loop: bool = False,
             units: dict[str, str] | None = None, **layout_overrides: Any) -> Recording:
    """Read a sensor CSV into a :class:`Recording`.

    Parameters
    ----------
    path : path
        The CSV file.
    layout : CsvLayout or preset name or None
        Column map. None = detect a preset (:func:`detect_csv_preset`), else the default layout
        (time in s in column 0, accelerometer in columns 1-3).
    fs : float
        Output rate, Hz.
    required : tuple of str
        Sensors that must be present in the layout.
    gt_steps : int, optional
        Known step count; overrides the layout's ``gt_steps_col``.
    units : dict, optional
        Override the layout's source units (e.g. ``{"acc": "g"}``).
    **layout_overrides
        Fields of :class:`CsvLayout` to replace (``time_unit="ms"``, ``acc=(...)``...).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    if layout is None:
        preset = detect_csv_preset(path)
        layout = PRESETS[preset] if preset else CsvLayout()
    elif isinstance(layout, str):
        if layout not in PRESETS:
            raise DataError(path, f"unknown CSV preset {layout!r}", f"one of {sorted(PRESETS)}")
        layout = PRESETS[layout]
    if layout_overrides:
        layout = replace(layout, **layout_overrides)
    if layout.time_unit not in TIME_UNITS:
        raise DataError(path, f"unknown time unit {layout.time_unit!r}", f"one of {sorted(TIME_UNITS)}")
    _not_another_format(path)
    delim, toks, is_header = _sniff(path)
    if layout == PRESETS["xio"]:
        _check_xio_header(path, toks)
    if layout.delimiter is not None:
        delim = layout.delimiter
    header = is_header if layout.header is None else layout.header
    names = toks if header else None
    try:
        with open_text(path, encoding="utf-8-sig") as fh, warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="genfromtxt: Empty input", category=UserWarning)  # said below
            data = np.genfromtxt(fh, delimiter=delim, skip_header=1 if header else 0, dtype=np.float64,
                                 invalid_raise=True, ndmin=2)
    except ValueError as e:
        raise DataError(path, f"malformed CSV: {e}".splitlines()[0])
    if data.size == 0:
        raise DataError(path, "no data rows (the file has a header only)" if header else "no data rows")
    if data.ndim != 2 or data.shape[1] < 2:
        raise DataError(path, f"CSV has {data.shape[1] if data.ndim == 2 else 1} column(s); "
                              "a time column and sensor columns expected")
    if data.shape[0] < 2:
        raise DataError(path, f"only {data.shape[0]} data rows")
    ncol = data.shape[1]

    def take(cols: Sequence[Col]) -> np.ndarray:
        idx = [_resolve(c, names, path) for c in cols]
        for i in idx:
            if not 0 <= i < ncol:
                raise DataError(path, f"column {i} out of range (file has {ncol} columns)")
        return data[:, idx]

    t = take([layout.t])[:, 0] * TIME_UNITS[layout.time_unit]
    streams: dict[str, Stream | None] = {}
    for sensor in ("acc", "gyr", "mag"):
        cols = getattr(layout, sensor)
        streams[sensor] = None if cols is None else Stream(t=t, x=take(cols), path=str(path))
    for sensor in required:
        if streams.get(sensor) is None:
            raise DataError(path, f"the CSV layout has no {sensor} columns but {sensor} is required")
    gt: dict[str, Any] = {"gt_closed_loop": bool(gt_closed_loop)}
    if gt_steps is not None:
        gt["gt_steps"] = int(gt_steps)
    elif layout.gt_steps_col is not None:
        col = take([layout.gt_steps_col])[:, 0]
        col = col[np.isfinite(col)]
        if col.size:
            gt["gt_steps"] = int(round(col[-1]))
    if gt_distance is not None:
        gt["gt_distance"] = float(gt_distance)
    u = {**layout.units, **(units or {})}
    return build_recording(streams, fs=fs, name=name or strip_compression_suffix(path).stem, source=str(path), required=required,
                           units={k: v for k, v in u.items() if streams.get(k) is not None},
                           max_nan_s=max_nan_s, max_gap_s=max_gap_s, allow_gaps=allow_gaps,
                           meta={"reader": "csv", "layout": repr(layout)}, **gt)
