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
    The column order and the units are read from the header (``Gyroscope X (rad/s)`` is read as
    rad/s, wherever the column is); an unknown or missing unit is a :class:`DataError`.

Without a layout or a preset, a header that names the sensor columns (``acc_x, acc_y, acc_z``,
``gyr_x``/``gyro_x``/``gx``, ``mag_x``/``magn_x``/``mx``, ``accelerometer_x`` ...; any order, an optional
unit in parentheses such as ``gyr_x (deg/s)``) gives the column map (:func:`_named_layout`); bare ``x``,
``y``, ``z`` columns and no sensor named (Sensor Logger's ``time,seconds_elapsed,z,y,x``) are the
accelerometer's, read by name (refused when the file's name says another sensor: ``Gyroscope.csv``,
``Gravity.csv``). The time column is a ``t``/``time``/``timestamp`` column, else column 0, in seconds unless
``time_unit`` says otherwise (checked, when nothing says so, on the spacing of the distinct time stamps).
A header without such names, and a file without a header, are read as time in column 0 and the
accelerometer in columns 1-3: a header naming one of those a time (``seconds_elapsed``) is refused, and
columns past the fourth are left unread with a warning (``meta["warnings"]``) saying how to map them.
A layout may also be given as a mapping of :class:`CsvLayout` fields
(``{"t": 0, "acc": [1, 2, 3], "gyr": [4, 5, 6], "mag": [7, 8, 9]}``).

Cells: a number, or an empty / ``nan`` cell (a missing value, bridged or trimmed by
:func:`src.imu.streams.build_recording`, which reports it). Any other text is a
:class:`DataError` naming the line.
"""
from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Sequence, Union

import numpy as np

from src.imu.compressed import open_text, strip_compression_suffix
from src.imu.recording import Recording
from src.imu.streams import Stream, build_recording, check_unit_keys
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


def _is_content(line: str) -> bool:
    """Whether a line holds a header or data (not blank, not only a ``#`` comment)."""
    return bool(line.split("#", 1)[0].strip())


def _sniff(path: Path) -> tuple[str, list[str], bool]:
    """Delimiter, cells and header-ness of the first line that is not blank or a ``#`` comment."""
    first = ""
    with open_text(path, encoding="utf-8-sig") as f:
        for line in f:
            if _is_content(line):
                first = line
                break
    if not first:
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
        if t0 > 1e9 and float(toks[0]).is_integer() and _ns_spacing(path, delim):  # nanosecond time stamps
            return "oxford"
    return None


def _ns_spacing(path: Path, delim: str, rows: int = 50) -> bool:
    """Whether the first time stamps of a header-less CSV are spaced like nanoseconds of a sensor
    stream (median step 10 us .. 10 s). Integer milliseconds since the epoch are also > 1e9, but
    step by ~1..1000: those are not Oxford traces."""
    ts = []
    try:
        with open_text(path, encoding="utf-8-sig") as f:
            for line in f:
                if len(ts) >= rows:
                    break
                if _is_content(line):
                    ts.append(float(line.split("#", 1)[0].split(delim, 1)[0]))
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    if len(ts) < 2:
        return True  # a single row: nothing to compare (read_csv then says there are too few rows)
    step = float(np.median(np.diff(ts)))
    return 1e4 <= step <= 1e10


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


_XIO_NAME = re.compile(r"^(time|gyroscope|accelerometer|magnetometer)(?:\s+([xyz]))?\s*(?:\((.*)\))?\s*$",
                       re.IGNORECASE)
_XIO_SENSOR = {"gyroscope": "gyr", "accelerometer": "acc", "magnetometer": "mag"}
# header unit (after µ/μ -> u, ² -> ^2) -> unit name of src.imu.streams / TIME_UNITS, per sensor
_XIO_UNITS = {
    "t": {"s": "s", "ms": "ms", "us": "us", "ns": "ns"},
    "gyr": {"deg/s": "deg/s", "°/s": "deg/s", "dps": "deg/s", "rad/s": "rad/s"},
    "acc": {"g": "g", "m/s^2": "m/s^2", "m/s2": "m/s^2"},
    "mag": {"uT": "uT", "nT": "nT", "G": "G", "mG": "mG", "gauss": "G"},
}


def _xio_layout(path: Path, toks: list[str]) -> CsvLayout:
    """The ``xio`` preset with its column indices and units taken from the header.

    ``Time (s)`` and ``<Sensor> <X|Y|Z> (<unit>)`` columns, in any order (other columns are
    ignored); each sensor's three axes must share one unit. Raises :class:`DataError` naming the
    column for a missing, unknown or inconsistent unit and for a repeated column.
    """
    _check_xio_header(path, toks)
    t_col: tuple[int, str] | None = None
    axes: dict[str, dict[str, tuple[int, str]]] = {"gyr": {}, "acc": {}, "mag": {}}
    for i, tok in enumerate(toks):
        m = _XIO_NAME.match(tok.strip())
        if not m:
            continue
        kind, axis, unit_txt = m.group(1).lower(), (m.group(2) or "").upper(), m.group(3)
        sensor = "t" if kind == "time" else _XIO_SENSOR[kind]
        if (sensor == "t") == bool(axis):
            continue  # "Time X (s)" or "Gyroscope (deg/s)": not a column of the layout
        if unit_txt is None or not unit_txt.strip():
            raise DataError(path, f"x-io column {tok!r} gives no unit in parentheses", ", ".join(_XIO_COLUMNS))
        raw = unit_txt.strip().replace("µ", "u").replace("μ", "u").replace("²", "^2")
        table = _XIO_UNITS[sensor]
        # case-blind, except magnetometer G (gauss) / mG, which a lower-case g would confuse
        unit = table.get(raw) or {k.lower(): v for k, v in table.items() if k not in ("G", "mG")}.get(raw.lower())
        if unit is None:
            raise DataError(path, f"x-io column {tok!r}: unknown unit {unit_txt.strip()!r}",
                            f"one of {sorted(set(table))}")
        if sensor == "t":
            if t_col is not None:
                raise DataError(path, f"x-io header has two time columns ({toks[t_col[0]]!r}, {tok!r})")
            t_col = (i, unit)
            continue
        if axis in axes[sensor]:
            raise DataError(path, f"x-io header has two {kind} {axis} columns "
                                  f"({toks[axes[sensor][axis][0]]!r}, {tok!r})")
        axes[sensor][axis] = (i, unit)
    if t_col is None or any(len(a) != 3 for a in axes.values()):  # e.g. "Time" spelt differently
        raise DataError(path, "x-io header lacks a time column or a sensor axis", ", ".join(_XIO_COLUMNS))
    units = {}
    for sensor in PRESETS["xio"].units:  # the preset's key order: the same repr when nothing differs
        a = axes[sensor]
        us = {a[k][1] for k in "XYZ"}
        if len(us) != 1:
            raise DataError(path, f"x-io {sensor} axes have different units "
                                  f"({', '.join(repr(toks[a[k][0]]) for k in 'XYZ')})")
        units[sensor] = us.pop()
    col = {s: tuple(a[k][0] for k in "XYZ") for s, a in axes.items()}
    return replace(PRESETS["xio"], t=t_col[0], gyr=col["gyr"], acc=col["acc"], mag=col["mag"],
                   time_unit=t_col[1], units=units)


_NAMED = re.compile(r"^(acc|accel|accelerometer|a|gyr|gyro|gyroscope|g|mag|magn|magnetometer|m)[ _.-]?([xyz])"
                    r"\s*(?:[(\[]([^)\]]*)[)\]])?$", re.IGNORECASE)
_NAMED_SENSOR = {"a": "acc", "g": "gyr", "m": "mag"}
#: a bare axis name (Sensor Logger's ``time,seconds_elapsed,z,y,x``): the accelerometer's, as the default layout's
_BARE_AXIS = re.compile(r"^([xyz])\s*(?:[(\[]([^)\]]*)[)\]])?$", re.IGNORECASE)
#: file names of a single-sensor export whose bare x, y, z are not an accelerometer with gravity
_NOT_ACC_FILE = re.compile(r"gyro|magnet|compass|gravity|orientation|rotation|uncalibrated|linear|barometer",
                           re.IGNORECASE)
#: a header cell that is plainly a time column, not an axis (``seconds_elapsed``, ``Timestamp``, ``elapsed (s)``)
_TIME_LIKE = re.compile(r"time|elapsed|^t$|^t[ _(\[]|seconds|^s$", re.IGNORECASE)
_NAMED_TIME = re.compile(r"^(t|time|timestamp)(?:[ _(\[].*)?$", re.IGNORECASE)


def _named_layout(path: Path, toks: list[str]) -> CsvLayout | None:
    """The column map a header gives by its names (see the module docstring), or None when it names no
    sensor column. Each named sensor needs its x, y and z columns (one unit for the three, canonical when
    none is given); the accelerometer must be among them. Bare ``x``, ``y``, ``z`` columns, when no sensor is
    named, are the accelerometer's (refused when the file's name says another sensor's). Raises
    :class:`DataError` naming the columns."""
    axes: dict[str, dict[str, tuple[int, str | None]]] = {}
    bare: dict[str, list[tuple[int, str | None]]] = {}
    t_col = None
    for i, tok in enumerate(toks):
        m = _NAMED.match(tok.strip())
        if m is None:
            b = _BARE_AXIS.match(tok.strip())
            if b is not None:
                bare.setdefault(b.group(1).lower(), []).append((i, b.group(2)))
            elif t_col is None and _NAMED_TIME.match(tok.strip()):
                t_col = i
            continue
        sensor = _NAMED_SENSOR.get(m.group(1).lower(), m.group(1).lower()[:3])
        axis = m.group(2).lower()
        if axis in axes.setdefault(sensor, {}):
            raise DataError(path, f"header has two {sensor} {axis} columns "
                                  f"({toks[axes[sensor][axis][0]]!r}, {tok!r})")
        axes[sensor][axis] = (i, m.group(3))
    if bare and not axes:   # x, y, z and no sensor named: the accelerometer's (as columns 1-3 are by default)
        cols = ", ".join(repr(toks[c]) for a in bare.values() for c, _ in a)
        for axis, a in bare.items():
            if len(a) > 1:
                raise DataError(path, f"header has {len(a)} {axis} columns ({cols}): which are the accelerometer's "
                                      "is ambiguous", "a layout naming the columns to read")
        fname = strip_compression_suffix(path).name
        if _NOT_ACC_FILE.search(fname):
            raise DataError(path, f"header names bare axis columns ({cols}) and the file name {fname!r} says they "
                                  "are not an accelerometer with gravity",
                            "the accelerometer's file (Sensor Logger: TotalAcceleration.csv), or a layout "
                            "{t: ..., acc: [x, y, z]} if they are")
        axes["acc"] = {axis: a[0] for axis, a in bare.items()}
    if not axes:
        return None
    names = "; ".join(f"{s}: {', '.join(repr(toks[c]) for c, _ in a.values())}" for s, a in axes.items())
    for sensor, a in axes.items():
        if len(a) != 3:
            raise DataError(path, f"header names {sensor} columns {', '.join(repr(toks[c]) for c, _ in a.values())} "
                                  f"but not all of x, y, z", "each named sensor with its x, y and z columns")
    if "acc" not in axes:
        raise DataError(path, f"header names sensor columns ({names}) but no accelerometer (acc_x, acc_y, acc_z)",
                        "acc_x, acc_y, acc_z columns, or a layout")
    units: dict[str, str] = {}
    for sensor, a in axes.items():
        given = {(u or "").strip() for _, u in a.values()}
        if len(given) != 1:
            raise DataError(path, f"{sensor} axes have different units "
                                  f"({', '.join(repr(toks[a[k][0]]) for k in 'xyz')})")
        raw = given.pop().replace("µ", "u").replace("μ", "u").replace("²", "^2")
        if not raw:
            continue
        table = _XIO_UNITS[sensor]
        unit = table.get(raw) or {k.lower(): v for k, v in table.items() if k not in ("G", "mG")}.get(raw.lower())
        if unit is None:
            raise DataError(path, f"column {toks[a['x'][0]]!r}: unknown unit {raw!r}", f"one of {sorted(set(table))}")
        units[sensor] = unit
    t = 0 if t_col is None else t_col
    col = {s: tuple(a[k][0] for k in "xyz") for s, a in axes.items()}
    if any(t in c for c in col.values()):
        raise DataError(path, f"header names sensor columns ({names}) but no time column (t, time or timestamp)")
    return replace(CsvLayout(), t=t, acc=col["acc"], gyr=col.get("gyr"), mag=col.get("mag"), units=units)


def _mapped_layout(path: Path, layout: Mapping[str, Any]) -> CsvLayout:
    """A :class:`CsvLayout` from a mapping of its fields (e.g. a config's ``csv_layout={t: 0, acc: [1, 2, 3],
    gyr: [4, 5, 6], mag: [7, 8, 9]}``); one :class:`DataError` line for an unknown field or a sensor
    that is not three columns."""
    known = [f.name for f in fields(CsvLayout)]
    unknown = sorted(str(k) for k in layout if k not in known)
    if unknown:
        raise DataError(path, f"CSV layout: unknown field {unknown[0]!r}", f"fields of {', '.join(known)}")
    d = {str(k): (tuple(v) if isinstance(v, (list, tuple)) else v) for k, v in layout.items()}
    for sensor in ("acc", "gyr", "mag"):
        v = d.get(sensor)
        if v is not None and (not isinstance(v, tuple) or len(v) != 3):
            raise DataError(path, f"CSV layout: {sensor}={layout[sensor]!r} is not three columns",
                            "three column indices or header names, or null")
    if isinstance(d.get("units"), Mapping):
        d["units"] = {str(k): str(v) for k, v in d["units"].items()}
    return CsvLayout(**d)


_MISSING = ("", "nan")  # the only non-numeric cells read as missing values (NaN)


_NUMBER = re.compile(r"[+-]?(?:\d+(\.\d*)?|(\.\d+))([eE][+-]?\d+)?")
_SAMPLE_ROWS = 200  # data rows whose number format the last line of a file without a final line end must match


def _cell_format(cell: str) -> tuple[int, bool] | None:
    """``(digits after the point, -1 for none; has an exponent)`` of a number cell, None for any other."""
    m = _NUMBER.fullmatch(cell.strip().strip('"').strip())
    if m is None:
        return None
    frac = m.group(1) or m.group(2)
    return (len(frac) - 1 if frac else -1, m.group(3) is not None)


def _check_last_line(path: Path, lineno: int, last: str, others: list[str], delim: str) -> None:
    """The last line of a file has no line end: raise :class:`DataError` unless it is a complete row.

    A cut mid-number still parses (``-40.62421`` -> ``-4``), so the line is accepted only when the
    writer evidently just omits the final line end (phyphox does): in ``others`` (sampled data rows,
    one field count) the last column has one number format with digits after the point (``%.9E``,
    ``%.5f``), and ``last`` has their field count and, in every column of one format there, that
    format. A cut anywhere in the last cell then changes it (a cut inside a two-digit exponent,
    ``E-10`` -> ``E-1``, is the one it cannot see).
    """
    def row_format(line: str) -> tuple[tuple[int, bool] | None, ...]:
        cells = line.rstrip("\r\n").split(delim)
        return tuple(_cell_format(c if delim == "," else c.replace(",", ".")) for c in cells)  # decimal comma

    rows = [row_format(o) for o in others]
    cut = f"the file ends in the middle of a line: truncated last line {lineno}"
    if len({len(r) for r in rows}) == 1:
        fixed = [col.pop() if len(col) == 1 else False for col in map(set, zip(*rows))]  # False: mixed formats
        if fixed and fixed[-1] and fixed[-1][0] > 0:
            got = row_format(last)
            cells, ref = last.split(delim), others[-1].rstrip("\r\n").split(delim)
            if len(got) != len(fixed):
                raise DataError(path, f"{cut} ({len(got)} of the {len(fixed)} fields of the other rows); "
                                      "re-copy the complete file")
            for j, (g, f) in enumerate(zip(got, fixed)):
                if f is not False and g != f:
                    raise DataError(path, f"{cut} (column {j + 1}: {cells[j].strip()!r} lacks the number format "
                                          f"of the other rows, e.g. {ref[j].strip()!r}); re-copy the complete file")
            return
    tail = last.strip()
    tail = tail if len(tail) <= 40 else "..." + tail[-37:]
    raise DataError(path, f"{cut} ({tail!r} has no line end); re-copy the complete file, "
                          "or end the line with a newline if it is complete")


def _all_numbers(line: str, delim: str) -> bool:
    """Whether every cell of a (comment-free) line is a number."""
    return all(_cell_format(c) is not None for c in line.rstrip("\r\n").split(delim))


def _read_numbers(path: Path, delim: str, header: bool) -> np.ndarray:
    """The numeric cells of a CSV, one row a line, as a float array.

    Blank lines and ``#`` comments are skipped (as ``np.genfromtxt`` did), also before the header
    (with ``header``, the first other line); empty and ``nan`` cells become NaN; cells may be quoted.
    A cell that is not a number, or a row whose field count differs from the first row's, raises
    :class:`DataError` naming the line; so does a last data line without a line end that
    :func:`_check_last_line` cannot tell from a line cut short.
    """
    rows: list[list[float]] = []
    ncol, first = 0, 0
    sample: list[str] = []
    prev = ""
    saw_comment = False
    with open_text(path, encoding="utf-8-sig") as fh:
        for lineno, line in enumerate(fh, start=1):
            raw = line
            if "#" in line:
                line = line.split("#", 1)[0]
            if not line.strip():
                saw_comment = saw_comment or bool(raw.strip())
                continue
            if header:
                header = False
                if not (saw_comment and _all_numbers(line, delim)):
                    continue  # the header line; a numeric row after a comment is data: the comment was the
                    # header (np.savetxt's "# a,b,c"), never a data row taken for the header
            if rows and not raw.endswith("\n") and "#" not in raw:  # no line end: the last line, maybe cut
                _check_last_line(path, lineno, raw, sample + [prev], delim)
            if len(sample) < _SAMPLE_ROWS:
                sample.append(raw)
            prev = raw
            cells = line.rstrip("\r\n").split(delim)
            try:
                if "_" in line:  # float() reads '1_000' as 1000: not a CSV number
                    raise ValueError
                row = [float(c) for c in cells]
            except ValueError:
                row = []
                for j, c in enumerate(cells):
                    v = c.strip().strip('"').strip()
                    if v.lower() in _MISSING:
                        row.append(float("nan"))
                        continue
                    try:
                        if "_" in v:
                            raise ValueError
                        row.append(float(v))
                    except ValueError:
                        raise DataError(path, f"line {lineno}: value {c.strip()!r} is not a number "
                                              f"(column {j + 1})") from None
            if not rows:
                ncol, first = len(row), lineno
            elif len(row) != ncol:
                raise DataError(path, f"line {lineno} has {len(row)} fields, expected {ncol} "
                                      f"(as on line {first})")
            rows.append(row)
    return np.array(rows, dtype=np.float64).reshape(len(rows), ncol)


def _resolve(col: Col, names: list[str] | None, path: Path) -> int:
    if isinstance(col, (int, np.integer)):
        return int(col)
    if names is None:
        raise DataError(path, f"column {col!r} given by name but the file has no header")
    low = [n.lower() for n in names]
    if str(col).lower() not in low:
        raise DataError(path, f"no column named {col!r}", f"one of {names}")
    return low.index(str(col).lower())


def _check_assumed_time_unit(path: Path, t: np.ndarray, layout: CsvLayout, max_gap_s: float = 0.5) -> None:
    """With no layout given and no preset matched, the time column is assumed to be in seconds:
    say so, and which unit would fit, when its spacing is no sensor's (a median spacing over
    ``max_gap_s``, every row a gap, or over 1 s: a 1 kHz log in ms has 1 "s" between rows).

    The spacing is that of the distinct time stamps: with one line per sensor reading, the sensors
    share stamps (acc, gyr and mag lines at one ms), and the spacing of the rows would be 0."""
    d = np.diff(np.unique(t[np.isfinite(t)]))
    if d.size == 0:
        return
    step = float(np.median(d))
    if step <= min(1.0, max_gap_s):
        return
    fits = [u for u in ("ms", "us", "ns") if 1e-4 <= step * TIME_UNITS[u] <= 1.0]
    # the option of each entry point: python -m src.pdr time_unit=..., the walk with photos recorded.time_unit=...
    hint = (f"pass time_unit={fits[0]!r}: time_unit={fits[0]} in src.pdr, recorded.time_unit={fits[0]} in "
            "src.localize" if fits else "pass time_unit= and the column map")
    raise DataError(path, f"no CSV preset matched, so column {layout.t} was assumed to be time in s; its median "
                          f"spacing of {step:g} s is no sensor rate ({hint}, or a layout)")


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
    layout : CsvLayout or preset name or mapping of CsvLayout fields or None
        Column map. None = detect a preset (:func:`detect_csv_preset`), else the columns a header
        names (:func:`_named_layout`), else the default layout (time in s in column 0, accelerometer
        in columns 1-3).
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
    if path.is_dir():
        raise DataError(path, "is a folder, not a CSV file")
    if not path.is_file():
        raise DataError(path, "file not found")
    check_unit_keys(units, path)
    assumed = layout is None and not layout_overrides
    named = False
    if layout is None:
        preset = detect_csv_preset(path)
        layout = PRESETS[preset] if preset else CsvLayout()
        assumed = assumed and preset is None
        named = preset is None
    elif isinstance(layout, str):
        if layout not in PRESETS:
            raise DataError(path, f"unknown CSV preset {layout!r}", f"one of {sorted(PRESETS)}")
        layout = PRESETS[layout]
    elif isinstance(layout, Mapping):
        layout = _mapped_layout(path, layout)
    elif not isinstance(layout, CsvLayout):
        raise DataError(path, f"CSV layout {layout!r} is not a preset name, a column map or a CsvLayout",
                        f"one of {sorted(PRESETS)} or {{t: 0, acc: [1, 2, 3], gyr: [4, 5, 6], mag: [7, 8, 9]}}")
    _not_another_format(path)
    delim, toks, is_header = _sniff(path)
    by_name = None
    if named and is_header:   # no layout, no preset: the sensor columns the header names (never left unread)
        by_name = _named_layout(path, toks)
        layout = by_name or layout
    # the default columns (time 0, accelerometer 1-3) read because nothing names the sensor columns
    default_cols = named and by_name is None and not {"t", "acc", "gyr", "mag"} & set(layout_overrides)
    if layout == PRESETS["xio"]:  # columns and units from the header; overrides still win
        layout = _xio_layout(path, toks)
    if layout_overrides:
        layout = replace(layout, **layout_overrides)
    if layout.time_unit not in TIME_UNITS:
        raise DataError(path, f"unknown time unit {layout.time_unit!r}", f"one of {sorted(TIME_UNITS)}")
    if layout.delimiter is not None:
        delim = layout.delimiter
    header = is_header if layout.header is None else layout.header
    names = toks if header else None
    if default_cols and header:
        for j in layout.acc or ():
            if isinstance(j, int) and j < len(toks) and _TIME_LIKE.search(toks[j]):
                raise DataError(path, f"header {', '.join(toks)!r} names no sensor columns (acc_x, .. or x, y, z), "
                                      f"so columns 1-3 would be the accelerometer, but column {j} is {toks[j]!r}, "
                                      "not an axis", "a layout naming the accelerometer columns, e.g. "
                                                     "csv_layout={t: 0, acc: [2, 3, 4]}")
    try:
        data = _read_numbers(path, delim, header)
    except UnicodeDecodeError as e:
        raise DataError(path, f"not a text CSV ({e.reason} at byte {e.start})") from None
    if data.size == 0:
        raise DataError(path, "no data rows (the file has a header only)" if header else "no data rows")
    if data.ndim != 2 or data.shape[1] < 2:
        raise DataError(path, f"CSV has {data.shape[1] if data.ndim == 2 else 1} column(s); "
                              "a time column and sensor columns expected")
    if data.shape[0] < 2:
        raise DataError(path, f"only {data.shape[0]} data rows")
    ncol = data.shape[1]
    read_warnings = []
    if default_cols and ncol > 4:   # the columns past the accelerometer would be dropped without a word
        what = "no header" if not header else "no sensor names in its header"
        read_warnings.append(
            f"{path}: {ncol} columns and {what}, so only time (column 0) and the accelerometer (columns 1-3) are "
            f"read; columns 4-{ncol - 1} are not: map them with csv_layout={{t: 0, acc: [1, 2, 3], gyr: [4, 5, 6], "
            "mag: [7, 8, 9]} (recorded.csv_layout in src.localize), or name them in a header (acc_x, gyr_x, mag_x, ...)")

    def take(cols: Sequence[Col]) -> np.ndarray:
        idx = [_resolve(c, names, path) for c in cols]
        for i in idx:
            if not 0 <= i < ncol:
                raise DataError(path, f"column {i} out of range (file has {ncol} columns)")
        return data[:, idx]

    t = take([layout.t])[:, 0] * TIME_UNITS[layout.time_unit]
    if assumed:
        _check_assumed_time_unit(path, t, layout, max_gap_s)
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
                           meta={"reader": "csv", "layout": repr(layout),
                                 **({"warnings": read_warnings} if read_warnings else {})}, **gt)
