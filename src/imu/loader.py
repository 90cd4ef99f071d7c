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

__all__ = ["load_recording", "detect_format", "reader_kwargs", "FORMATS"]

FORMATS = ("auto", "ipin", "ilc", "phyphox", "csv")


def reader_kwargs(cfg: Any) -> dict[str, Any]:
    """The reader options of a command's config, checked before any work, as keyword arguments of
    :func:`load_recording`: ``max_gap_s`` (a number > 0), ``allow_gaps`` (true / false: ``allow_gaps=no`` is
    an error, not a true value), ``units`` (``{acc: g, gyr: deg/s}``; a key that is no sensor, ``{gyro: ...}``,
    would be ignored, so it is an error) and the shorthands ``acc_unit`` / ``gyr_unit`` / ``mag_unit`` (over
    ``units``), each a known unit. The top-level options of ``python -m src.pdr`` (conf/pdr.yaml) and
    ``python -m src.localize`` (conf/localize.yaml), so the readers' hints (``pass allow_gaps=True ...``,
    ``pass acc_unit='g' to convert``) name options of both."""
    from omegaconf import DictConfig, OmegaConf

    from src.imu.streams import ACC_UNITS, GYR_UNITS, MAG_UNITS, check_unit_keys
    from src.utils.validate import check_bool, check_float

    kw: dict[str, Any] = {"max_gap_s": check_float(cfg, "max_gap_s", lo=0, lo_open=True),
                          "allow_gaps": check_bool(cfg, "allow_gaps")}
    raw = cfg.get("units")
    if raw and not isinstance(raw, (DictConfig, dict)):
        raise DataError(None, f"units={raw!r}: expected a mapping such as units={{acc: g, gyr: deg/s}} "
                              "(or acc_unit=g gyr_unit=deg/s)")
    units = (OmegaConf.to_container(raw, resolve=True) if isinstance(raw, DictConfig) else dict(raw)) if raw else {}
    check_unit_keys(units)  # a mistyped key ({gyro: deg/s}) would be ignored
    for sensor in ("acc", "gyr", "mag"):
        if cfg.get(f"{sensor}_unit"):
            units[sensor] = cfg.get(f"{sensor}_unit")
    tables = {"acc": ACC_UNITS, "gyr": GYR_UNITS, "mag": MAG_UNITS}
    for sensor, unit in units.items():
        if str(unit) not in tables[sensor]:
            key = f"{sensor}_unit" if cfg.get(f"{sensor}_unit") else f"units.{sensor}"
            raise DataError(None, f"{key}={unit!r}: unknown unit", f"one of {sorted(tables[sensor])}")
    if units:
        kw["units"] = {str(k): str(v) for k, v in units.items()}
    return kw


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
