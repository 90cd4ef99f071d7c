"""The job of ``python -m src.pdr`` (conf/pdr.yaml): load a recording (or a folder), run PDR, write the outputs."""
from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from src.imu.loader import reader_kwargs
from src.imu.phyphox import is_phyphox_dir
from src.utils.errors import DataError
from src.utils.io import is_folder
from src.utils.runtime import require_values
from src.utils.validate import (check_bool, check_float, check_sweep_output, check_writable, given_path,
                                names_a_folder)

__all__ = ["run"]


def _number(key: str, value: Any, kind: type) -> Any:
    """``int``/``float`` of a command-line value, or a one-line DataError naming the key."""
    try:
        return kind(value)
    except (TypeError, ValueError):
        raise DataError(None, f"{key}={value!r} is not a{'n integer' if kind is int else ' number'}") from None


#: single-file mode's JSON name in the run folder (``output`` null) or in a folder ``output=DIR/``
DEFAULT_JSON = "pdr.json"


def folder_output_dir(cfg: DictConfig) -> Path:
    """Folder mode: the folder of ``pdr_folder.{json,md}`` and ``pdr_folder_cdf.png``. ``output=`` an
    existing folder, or a path ending in ``/``, is that folder; any other path (the JSON path of
    single-file mode) names the folder it is in; null: the run folder (``paths.output_dir``). ``~`` is
    expanded."""
    if not cfg.get("output"):
        return Path(str(cfg.paths.output_dir))
    out = given_path(cfg.output)
    return out if names_a_folder(cfg.output) or is_folder(out, "output") else out.parent


def file_output_path(cfg: DictConfig) -> Path:
    """Single-file mode: the JSON path (the trajectory figure goes beside it). ``output=`` a path ending in
    ``/`` is a folder, as in folder mode: ``<that folder>/pdr.json`` (created if missing); any other path is
    the JSON path itself (an existing folder of that name is refused by the write check); null:
    ``<run folder>/pdr.json``. ``~`` is expanded, as in folder mode."""
    if not cfg.get("output"):
        return Path(str(cfg.paths.output_dir)) / DEFAULT_JSON
    out = given_path(cfg.output)
    return out / DEFAULT_JSON if names_a_folder(cfg.output) else out


def run(cfg: DictConfig) -> dict[str, Any]:
    """Load, run PDR, write outputs; returns the report.

    ``recording`` a folder (not a phyphox export): folder mode (:func:`src.pdr.folder.run_folder`).
    There ``gt_steps`` / ``gt_distance`` (one walk's ground truth) are refused with a one-line
    DataError, since they would replace every file's own; ``closed_loop=true`` is kept as a flag for
    all files (no format records it, so it replaces nothing: it adds the loop closure per row).
    Sensors required: accelerometer and gyroscope (CSV: accelerometer), see :func:`src.pdr.folder.load_for_pdr`;
    the magnetometer is used when present. ``output`` is the JSON path of one recording (a path ending in
    ``/``: ``pdr.json`` in that folder, :func:`file_output_path`); in folder mode the folder of the tables
    (:func:`folder_output_dir`: an existing folder or a path ending in ``/`` is that folder, a file path the
    folder it is in). ``~`` in ``recording`` / ``output`` is expanded in both modes. In a multirun (``-m``)
    an ``output`` outside the job's own folder is refused (every job would write the same files). The
    output files are checked writable before any work (:func:`src.utils.validate.check_writable`: a
    one-line DataError, not a traceback after the run; so is a path that cannot be looked up, a part over
    255 bytes or a symlink loop, :func:`src.utils.io.stat_path`). The reader options and the true/false
    ones (``fs``; ``max_gap_s``, ``allow_gaps``, ``units`` / ``acc_unit`` ...:
    :func:`src.imu.loader.reader_kwargs`; ``closed_loop``, ``plot``) are checked first: ``allow_gaps=no`` is
    an error, not a true value."""
    from src.pdr.folder import load_for_pdr
    from src.pdr.pipeline import run_pdr
    from src.pdr.report import summary_line, write_outputs

    require_values(cfg)
    kw: dict[str, Any] = {"fs": check_float(cfg, "fs", lo=0, lo_open=True), **reader_kwargs(cfg)}
    plot = check_bool(cfg, "plot")
    closed_loop = check_bool(cfg, "closed_loop", default=False)
    path = given_path(cfg.recording)
    folder_mode = is_folder(path, "recording") and not is_phyphox_dir(path)
    if folder_mode:
        given = [k for k in ("gt_steps", "gt_distance") if cfg.get(k) is not None]
        if given:
            raise DataError(path, f"{' / '.join(given)}: one recording's ground truth, not applied to every file of "
                                  f"a folder (each keeps its own); run that file alone: recording=FILE {given[0]}=...")
    if cfg.get("gt_steps") is not None:
        kw["gt_steps"] = _number("gt_steps", cfg.gt_steps, int)
    if cfg.get("gt_distance") is not None:
        kw["gt_distance"] = _number("gt_distance", cfg.gt_distance, float)
    if closed_loop:
        kw["gt_closed_loop"] = True
    if cfg.get("csv_layout"):   # a preset name, or a column map {t: 0, acc: [1, 2, 3], ...} (src.imu.csvfile)
        lay = cfg.csv_layout
        kw["layout"] = OmegaConf.to_container(lay) if isinstance(lay, DictConfig) else str(lay)
    if cfg.get("time_unit"):
        kw["time_unit"] = str(cfg.time_unit)
    try:
        pdr_cfg = instantiate(cfg.pdr, _convert_="all")
    except Exception as e:  # ValueError from PDRConfig.validate, wrapped by hydra's instantiate
        cause = e.__cause__ or e
        raise DataError(None, f"invalid pdr.* setting: {str(cause).splitlines()[0]}") from None
    if folder_mode:
        from src.pdr.folder import run_folder

        out_dir = folder_output_dir(cfg)
        check_sweep_output(cfg, out_dir)
        for name in ("pdr_folder.json", "pdr_folder.md") + (("pdr_folder_cdf.png",) if plot else ()):
            check_writable(out_dir / name, "output")
        rep = run_folder(path, pdr_cfg, out_dir, plot=plot, **kw)
        for w in rep["warnings"]:
            print(f"warning: {w}", file=sys.stderr)
        print(rep["table"], end="")
        print(f"table: {rep['markdown']}")
        if "plot" in rep:
            print(f"plot: {rep['plot']}")
        elif "no_plot" in rep:
            print(f"plot: none ({rep['no_plot']})")
        return rep
    out = file_output_path(cfg)
    check_sweep_output(cfg, out)
    check_writable(out, "output")
    if plot:
        check_writable(out.with_name(out.stem + "_trajectory.png"), "output")
    rec = load_for_pdr(str(path), format=str(cfg.format), **kw)
    res = run_pdr(rec, pdr_cfg)
    rep = write_outputs(rec, res, out, plot=plot)
    for w in rep.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr)
    print(summary_line(rep))
    print(f"json: {rep['json']}")
    if "plot" in rep:
        print(f"plot: {rep['plot']}")
    return rep
