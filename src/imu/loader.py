"""One entry point for all recording formats, with format auto-detection."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from src.imu.compressed import strip_compression_suffix
from src.imu.csvfile import detect_csv_preset, read_csv
from src.imu.ilc import is_ilc_file, read_ilc
from src.imu.ipin import is_ipin_file, read_ipin
from src.imu.phyphox import is_phyphox_dir, read_phyphox
from src.imu.recording import Recording
from src.utils.errors import DataError

__all__ = ["load_recording", "detect_format", "FORMATS"]

FORMATS = ("auto", "ipin", "ilc", "phyphox", "csv")


def detect_format(path: str | Path) -> str:
    """``"phyphox"`` for an export folder, ``"ipin"`` for a GetSensorData logfile, ``"ilc"`` for an
    ILC 2.0 path file, ``"csv"`` otherwise. Files may be ``.xz``/``.gz``/``.bz2`` compressed.

    Raises :class:`DataError` when the path does not exist or is a folder without phyphox files.
    """
    p = Path(path)
    if not p.exists():
        raise DataError(p, "recording not found")
    if p.is_dir():
        if is_phyphox_dir(p):
            return "phyphox"
        raise DataError(p, "folder is not a phyphox export", "Accelerometer.csv (+ Gyroscope.csv, Magnetometer.csv)")
    if is_ipin_file(p):
        return "ipin"
    if is_ilc_file(p):
        return "ilc"
    if strip_compression_suffix(p).suffix.lower() in (".csv", ".txt", ".tsv") or detect_csv_preset(p):
        return "csv"
    raise DataError(p, "cannot detect the recording format", "GetSensorData .txt, phyphox folder or CSV")


def load_recording(path: str | Path, format: str = "auto", **kwargs: Any) -> Recording:
    """Read a recording of any supported format.

    Parameters
    ----------
    path : path
        File or phyphox folder.
    format : {"auto", "ipin", "ilc", "phyphox", "csv"}
        Reader to use; ``auto`` calls :func:`detect_format`.
    **kwargs
        Passed to the reader (``fs``, ``required``, ``allow_gaps``, ``gt_steps``, ``gt_distance``,
        ``units``; for CSV also ``layout`` -- a preset name, a :class:`~src.imu.csvfile.CsvLayout` or a
        mapping of its fields; None reads the columns a header names -- and layout fields such as
        ``time_unit``, which the other formats ignore). ``acc_unit``, ``gyr_unit`` and
        ``mag_unit`` are shorthands for ``units={"acc": ..., ...}`` (e.g. ``acc_unit="g"`` converts
        data in g instead of rejecting them).
    """
    units = dict(kwargs.pop("units", None) or {})
    for sensor in ("acc", "gyr", "mag"):
        u = kwargs.pop(f"{sensor}_unit", None)
        if u is not None:
            units[sensor] = u
    if units:
        kwargs["units"] = units
    if format not in FORMATS:
        raise DataError(path, f"unknown format {format!r}", f"one of {FORMATS}")
    fmt = detect_format(path) if format == "auto" else format
    if fmt in ("ipin", "ilc"):
        closed = kwargs.pop("gt_closed_loop", None)
        kwargs.pop("layout", None)
        kwargs.pop("time_unit", None)
        rec = (read_ipin if fmt == "ipin" else read_ilc)(path, **kwargs)
        if closed is not None:  # the user's word that the walk ends where it began (loop-closure metric)
            rec.gt_closed_loop = bool(closed)
        return rec
    if fmt == "phyphox":
        kwargs.pop("layout", None)
        kwargs.pop("time_unit", None)
        return read_phyphox(path, **kwargs)
    if "required" not in kwargs:
        kwargs["required"] = ("acc",)
    return read_csv(path, **kwargs)
