"""Reader for IPIN "GetSensorData" logfiles (one sensor reading per ``;``-separated line).

Format (from the ``%`` header the app writes at the top of each file)::

    ACCE;AppTimestamp(s);SensorTimestamp(s);Acc_X(m/s^2);Acc_Y(m/s^2);Acc_Z(m/s^2);Accuracy
    GYRO;AppTimestamp(s);SensorTimestamp(s);Gyr_X(rad/s);Gyr_Y(rad/s);Gyr_Z(rad/s);Accuracy
    MAGN;AppTimestamp(s);SensorTimestamp(s);Mag_X(uT);;Mag_Y(uT);Mag_Z(uT);Accuracy
    AHRS;AppTimestamp(s);SensorTimestamp(s);PitchX(deg);RollY(deg);YawZ(deg);Quat(2);Quat(3);Quat(4);Accuracy
    POSI;Timestamp(s);Counter;Latitude(degrees);Longitude(degrees);floor ID;Building ID

Compressed logfiles (``.xz``, ``.gz``, ``.bz2``) are read transparently
(:func:`src.imu.compressed.open_text`). A file whose last line has no line end was cut mid-line
(an interrupted copy or download) and is rejected rather than scored on what is left.

``AHRS`` lines (Android's own orientation: ``Quat(2..4)`` = x, y, z of the rotation vector,
device -> ENU, ``w = sqrt(1 - x^2 - y^2 - z^2)``) become ``Recording.phone_orientation``, on the
same clock as the other sensors.

The header's MAGN line has a stray ``;;`` the data lines do not have, so the reader maps fields by
the *names* in the header after dropping its empty fields, and checks the data lines' field count.
Data lines keep every field in place: an empty value is a one-line error naming the line type, never a
shift of the values after it.

Clocks. ``AppTimestamp`` is when the app read the value (common to all sensors, jittery);
``SensorTimestamp`` is when the sensor captured it (accurate spacing, arbitrary origin). POSI
lines carry only the app clock. The reader uses SensorTimestamp for sample spacing and maps it
onto the app clock with one constant offset, ``offset = median(App - Sensor)`` over all ACCE,
GYRO and MAGN lines (they share the sensor clock); per-sensor medians that disagree by more than
``max_clock_disagreement_s`` raise a DataError. Clock drift between the two clocks (~2 ppm in the
IPIN 2023 files, i.e. < 1 ms over a trial) is ignored. The recording's ``t`` and the POSI times
are both on the app clock.
"""
from __future__ import annotations

from array import array
from pathlib import Path
from typing import Any

import numpy as np

from src.imu.compressed import open_text, strip_compression_suffix
from src.utils.geo import polyline_length, wgs84_to_en
from src.imu.recording import Recording
from src.imu.streams import Stream, build_recording
from src.utils.errors import DataError

__all__ = ["read_ipin", "parse_ipin_header", "is_ipin_file"]

_DEFAULT_SPEC = {
    "ACCE": ["AppTimestamp", "SensorTimestamp", "Acc_X", "Acc_Y", "Acc_Z", "Accuracy"],
    "GYRO": ["AppTimestamp", "SensorTimestamp", "Gyr_X", "Gyr_Y", "Gyr_Z", "Accuracy"],
    "MAGN": ["AppTimestamp", "SensorTimestamp", "Mag_X", "Mag_Y", "Mag_Z", "Accuracy"],
    "POSI": ["Timestamp", "Counter", "Latitude", "Longitude", "floor ID", "Building ID"],
    "AHRS": ["AppTimestamp", "SensorTimestamp", "PitchX", "RollY", "YawZ", "Quat(2)", "Quat(3)", "Quat(4)",
             "Accuracy"],
}
_SENSOR_OF = {"ACCE": "acc", "GYRO": "gyr", "MAGN": "mag"}


def is_ipin_file(path: str | Path) -> bool:
    """True if the first non-empty lines look like a GetSensorData logfile."""
    try:
        with open_text(path) as f:
            for _ in range(200):
                line = f.readline()
                if not line:
                    break
                if "GetSensorData" in line or line[:5] in ("ACCE;", "GYRO;", "MAGN;", "POSI;"):
                    return True
    except (OSError, DataError):
        return False
    return False


def _field_name(tok: str) -> str:
    tok = tok.strip().strip("'").strip()
    if tok.startswith("Quat("):  # Quat(2), Quat(3), Quat(4): keep the component number
        return tok.split(")")[0] + ")"
    return tok.split("(")[0].strip()


def parse_ipin_header(lines: list[str]) -> dict[str, list[str]]:
    """Field names per line type from the ``%`` header (``ACCE``/``GYRO``/``MAGN``/``POSI``).

    Empty fields (the header's ``;;`` typo) are dropped; missing types fall back to the
    documented GetSensorData v2 layout.
    """
    spec = {k: list(v) for k, v in _DEFAULT_SPEC.items()}
    for line in lines:
        if not line.startswith("%") or "'" not in line:
            continue
        body = line.split("'", 1)[1].rsplit("'", 1)[0] if line.count("'") >= 2 else line.split("'", 1)[1]
        toks = body.split(";")
        kind = toks[0].strip()
        if kind in spec:
            names = [_field_name(t) for t in toks[1:]]
            spec[kind] = [n for n in names if n]
    return spec


def _col(spec: list[str], *candidates: str) -> int:
    low = [s.lower() for s in spec]
    for c in candidates:
        if c.lower() in low:
            return low.index(c.lower())
    raise KeyError(candidates)


def _fields(kind: str, sp: list[str]) -> tuple[int, ...] | None:
    """Positions of the five fields read from a ``kind`` line under header ``sp``: AppTimestamp,
    SensorTimestamp and X/Y/Z (AHRS: ``Quat(2..4)``); None when the header does not name them."""
    try:
        ia, iss = _col(sp, "AppTimestamp"), _col(sp, "SensorTimestamp")
        rest = ([_col(sp, f"Quat({k})") for k in (2, 3, 4)] if kind == "AHRS"
                else [i for i, n in enumerate(sp) if n.lower().endswith(("_x", "_y", "_z"))][:3])
    except KeyError:
        return None
    return (ia, iss, *rest) if len(rest) == 3 else None


class _SensorLines:
    """The ACCE/GYRO/MAGN/AHRS lines of one type, parsed as they are read: the five fields of
    :func:`_fields` as floats, 40 B a line (keeping every line's fields as strings until the end of the
    file took ~630 B a line). Refusals wait for the end of the file, so that they come in the same
    order as before: the first malformed value, else the count of lines with too few fields."""

    __slots__ = ("idx", "need", "vals", "short", "error")

    def __init__(self, kind: str, sp: list[str]) -> None:
        self.idx = _fields(kind, sp)
        self.need = max(self.idx) + 1 if self.idx is not None else 0
        self.vals = array("d")
        self.short = 0
        self.error = ""   # the first malformed value's message

    def add(self, v: list[str]) -> None:
        if self.idx is None or self.error:   # refused (or unused: AHRS) at the end anyway
            return
        if len(v) < self.need:
            self.short += 1
            return
        try:
            row = [float(v[i]) for i in self.idx]
        except ValueError as e:
            self.error = str(e)
            return
        self.vals.extend(row)

    def array(self) -> np.ndarray:
        """(n, 5) float64 rows (a view of the parsed values)."""
        return np.frombuffer(self.vals, dtype=np.float64).reshape(-1, 5)


def _scan(path: Path, spec: dict[str, list[str]] | None
          ) -> tuple[list[str], dict[str, _SensorLines], list[list[str]], list[int], str]:
    """One pass over the file: header lines, the parsed sensor lines, POSI fields and line numbers, last line.

    ``spec=None``: each line type is parsed with the header read before its first data line (the
    caller reads the file again with the whole header when a later ``%`` line changed a mapping)."""
    header: list[str] = []
    sensors: dict[str, _SensorLines] = {}
    posi: list[list[str]] = []
    posi_lines: list[int] = []  # file line number of each POSI row (for error messages)
    last = "\n"
    with open_text(path) as f:
        for lineno, line in enumerate(f, 1):
            last = line
            if line.startswith("%"):
                header.append(line)
                continue
            kind = line[:4]
            if kind in _DEFAULT_SPEC and len(line) > 5 and line[4] == ";":
                # fields keep their positions: an empty field in the middle must not shift the values
                # after it one column left (only trailing empty fields, from a final ';', are dropped)
                v = line.rstrip("\r\n").split(";")[1:]
                while v and not v[-1].strip():
                    v.pop()
                if kind == "POSI":
                    posi.append(v)
                    posi_lines.append(lineno)
                    continue
                lines = sensors.get(kind)
                if lines is None:
                    lines = sensors[kind] = _SensorLines(kind, (spec or parse_ipin_header(header))[kind])
                lines.add(v)
    return header, sensors, posi, posi_lines, last


def read_ipin(path: str | Path, *, fs: float = 100.0, max_clock_disagreement_s: float = 0.05,
              required: tuple[str, ...] = ("acc", "gyr", "mag"), max_gap_s: float = 0.5,
              allow_gaps: bool = False, max_nan_s: float = 0.1, name: str | None = None,
              gt_steps: int | None = None, gt_distance: float | None = None,
              units: dict[str, str] | None = None) -> Recording:
    """Read a GetSensorData logfile into a :class:`Recording` resampled to ``fs`` Hz.

    Parameters
    ----------
    path : path
        The ``.txt`` logfile.
    fs : float
        Output rate (linear interpolation, see :mod:`src.imu.streams`).
    max_clock_disagreement_s : float
        Largest allowed difference between the per-sensor App-minus-Sensor clock offsets.
    required : tuple of str
        Sensors that must be present.
    gt_steps, gt_distance : optional
        Known ground truth to attach. If ``gt_distance`` is None and the file has POSI lines,
        the length of the polyline through the surveyed points is used.

    Returns
    -------
    Recording
        ``t`` on the app clock; ``gt_points`` = POSI points ``[t_app, east, north]`` with the first
        POSI point as origin (``origin_wgs84``).
    """
    path = Path(path)
    if path.is_dir():
        raise DataError(path, "is a folder, not an IPIN GetSensorData logfile")
    if not path.is_file():
        raise DataError(path, "file not found")
    header, sensors, posi_rows, posi_lines, last = _scan(path, None)
    if not last.endswith("\n"):
        raise DataError(path, f"the file ends in the middle of a line ({last[:40].strip()!r}...): truncated; "
                              "re-copy the complete logfile")
    spec = parse_ipin_header(header)
    if any(lines.idx != _fields(kind, spec[kind]) for kind, lines in sensors.items()):
        # a header line after the data moved a field: read again with the whole header
        header, sensors, posi_rows, posi_lines, last = _scan(path, spec)
    if not any(k in sensors for k in ("ACCE", "GYRO", "MAGN")):
        raise DataError(path, "no ACCE/GYRO/MAGN lines found", "a GetSensorData logfile")
    raw: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for kind, sensor in _SENSOR_OF.items():
        lines = sensors.get(kind)
        if lines is None:
            continue
        sp = spec[kind]
        if not {"apptimestamp", "sensortimestamp"} <= {n.lower() for n in sp}:
            raise DataError(path, f"{kind} header has no AppTimestamp/SensorTimestamp fields")
        if lines.idx is None:
            raise DataError(path, f"{kind} header does not name X/Y/Z fields: {sp}")
        if lines.error:
            raise DataError(path, f"malformed {kind} line: {lines.error}")
        if lines.short:
            raise DataError(path, f"{lines.short} {kind} lines have fewer than {lines.need} fields", ";".join(sp))
        arr = lines.array()
        raw[sensor] = (arr[:, 0], arr[:, 1], arr[:, 2:5])
    # one clock offset: app = sensor + offset
    offs = {s: float(np.median(a - b)) for s, (a, b, _) in raw.items()}
    all_off = np.concatenate([a - b for (a, b, _) in raw.values()])
    offset = float(np.median(all_off))
    spread = max(offs.values()) - min(offs.values())
    if spread > max_clock_disagreement_s:
        raise DataError(path, f"SensorTimestamp clocks of the sensors disagree by {spread:.3f} s "
                              f"(offsets {offs}); cannot map them onto one app clock")
    streams = {s: Stream(t=b + offset, x=x, path=str(path)) for s, (a, b, x) in raw.items()}
    gt: dict[str, Any] = {}
    if posi_rows:
        sp = spec["POSI"]
        it, ilat, ilon = _col(sp, "Timestamp"), _col(sp, "Latitude"), _col(sp, "Longitude")
        posi = np.empty((len(posi_rows), 3))
        for k, (v, lineno) in enumerate(zip(posi_rows, posi_lines)):
            for j, (i, field) in enumerate(((it, sp[it]), (ilat, sp[ilat]), (ilon, sp[ilon]))):
                val = v[i].strip() if i < len(v) else ""
                try:
                    posi[k, j] = float(val)
                except ValueError:
                    raise DataError(path, f"line {lineno}: malformed POSI line: {field} is {val!r}, not a number")
                if not np.isfinite(posi[k, j]):  # NaN would slip past the monotonic check (NaN < x is False)
                    raise DataError(path, f"line {lineno}: malformed POSI line: {field} is {val!r}, "
                                          "not a finite number")
        if np.any(np.diff(posi[:, 0]) < 0):
            raise DataError(path, "POSI time stamps are not monotonic")
        lat0, lon0 = float(posi[0, 1]), float(posi[0, 2])
        en = wgs84_to_en(posi[:, 1], posi[:, 2], lat0, lon0)
        gt["gt_points"] = np.column_stack([posi[:, 0], en])
        gt["origin_wgs84"] = (lat0, lon0)
        gt["gt_distance"] = polyline_length(en) if gt_distance is None else float(gt_distance)
    elif gt_distance is not None:
        gt["gt_distance"] = float(gt_distance)
    if gt_steps is not None:
        gt["gt_steps"] = int(gt_steps)
    phone = _phone_orientation(sensors.get("AHRS"), offset, path)
    meta = {"reader": "ipin", "clock_offset_s": offset, "clock_offsets_per_sensor_s": offs,
            "header_fields": {k: spec[k] for k in ("ACCE", "GYRO", "MAGN", "POSI")}}
    rec = build_recording(streams, fs=fs, name=name or strip_compression_suffix(path).stem, source=str(path),
                          required=required, units=units, max_nan_s=max_nan_s, max_gap_s=max_gap_s,
                          allow_gaps=allow_gaps, meta=meta, **gt)
    rec.phone_orientation = phone
    return rec


def _phone_orientation(lines: _SensorLines | None, offset: float, path: Path) -> np.ndarray | None:
    """``[t, w, x, y, z]`` rows from AHRS lines (SensorTimestamp + offset; app clock if that is off);
    lines with too few fields are skipped, and a header without the fields means no orientation."""
    if lines is None or lines.idx is None:
        return None
    if lines.error:
        raise DataError(path, f"malformed AHRS line: {lines.error}")
    a = lines.array()
    if a.shape[0] < 2:
        return None
    t = a[:, 1] + offset
    if not np.median(np.abs(t - a[:, 0])) < 1.0:  # AHRS sensor clock not the IMU's: use the app clock
        t = a[:, 0]
    xyz = a[:, 2:5]
    w = np.sqrt(np.clip(1.0 - np.sum(xyz ** 2, axis=1), 0.0, None))
    q = np.column_stack([w, xyz])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    order = np.argsort(t, kind="stable")
    return np.column_stack([t[order], q[order]])
