"""Folder mode: every recording in a folder -> one table and one error CDF (``python -m src.pdr recording=DIR``).

Methods compared on each recording (same steps and step lengths, only the heading differs between
the first and the last):

* ``PDR`` -- the configured PDR with ``use_mdr=False`` (magnetometer always trusted);
* ``MDR-PDR`` -- the configured PDR as given (``pdr=...`` / ``pdr.<field>=...``);
* ``phone`` -- the phone's own orientation (IPIN ``AHRS`` lines, ILC ``TYPE_ROTATION_VECTOR``), see
  :mod:`src.pdr.phone`; skipped for recordings without one.

Heading alignment: the configured ``heading_mode`` (``absolute`` = magnetometer + declination,
which assumes the ground-truth frame points north). For recordings whose ground truth is in a
floor plan's own frame (ILC 2.0: ``meta["gt_frame"] == "floor_plan"``), whose axes need not point
north, the table also reports ``gt_segment`` (heading rotated onto the first waypoint segment).

Which files are recordings (:func:`recording_paths`): phyphox export sub-folders, and the
``.txt``/``.csv``/``.tsv`` files (plain or compressed) that a format detector recognises: an IPIN
GetSensorData log (:func:`src.imu.ipin.is_ipin_file`), an ILC 2.0 path file
(:func:`src.imu.ilc.is_ilc_file`), a CSV preset (:func:`src.imu.csvfile.detect_csv_preset`) or a
sensor CSV (first data row, after an optional header line, of at least four numbers: time and three
axes). Any other such file (a README.txt of notes) is skipped with a one-line warning on stderr; a
recognised file that fails to load is an error. Files of other types are ignored.

Ground truth is each file's own. The per-recording options of ``python -m src.pdr`` (``gt_steps``,
``gt_distance``) describe one walk and are refused for a folder (:func:`run_folder`). ``closed_loop``
is kept as a flag for every file: no format records it, so it never replaces a file's own ground
truth; it adds the loop-closure distance (|end - start| of the track) to each row.
"""
from __future__ import annotations

import re
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from src.imu.compressed import COMPRESSED_SUFFIXES, open_text
from src.imu.recording import Recording
from src.pdr.config import PDRConfig
from src.pdr.evaluate import evaluate_pdr
from src.pdr.phone import run_phone_pdr
from src.pdr.pipeline import run_pdr
from src.utils.cdf import percentile_cdf
from src.utils.errors import DataError
from src.utils.io import atomic_write_json, atomic_write_text, atomic_write_with, output_set

__all__ = ["recording_format", "recording_paths", "recordings_in", "load_for_pdr", "run_folder", "METHODS",
           "PER_RECORDING_OPTIONS", "PDR_REQUIRED"]

METHODS = ("PDR", "MDR-PDR", "phone")
_EXT = (".txt", ".csv", ".tsv")
#: Reader options that are one walk's ground truth: refused in folder mode (they would replace every file's own).
PER_RECORDING_OPTIONS = ("gt_steps", "gt_distance")
#: Sensors ``python -m src.pdr`` requires of a phone export (IPIN, ILC, phyphox); the magnetometer is used when present.
PDR_REQUIRED = ("acc", "gyr")


def _is_sensor_csv(path: Path) -> bool:
    """True if the first data row (the first line, or the second after a header line) is at least four
    numbers separated by ``,`` ``;`` or tab (time + three axes: the default CSV layout)."""
    try:
        with open_text(path, encoding="utf-8-sig") as f:
            lines = [f.readline() for _ in range(2)]
    except (OSError, ValueError, DataError):  # ValueError: undecodable bytes
        return False
    for line in lines:
        line = line.strip()
        if not line:
            return False
        delim = max([",", ";", "\t"], key=line.count)
        toks = [x.strip().strip('"') for x in line.split(delim)]
        try:
            [float(x) for x in toks]
        except ValueError:
            continue   # a header line: look at the next one
        return len(toks) >= 4
    return False


def recording_format(path: str | Path) -> str | None:
    """The format a detector recognises in ``path`` (``"phyphox"``, ``"ipin"``, ``"ilc"``, a CSV preset
    name, ``"csv"``), or None when it is not a recording."""
    from src.imu.csvfile import detect_csv_preset
    from src.imu.ilc import is_ilc_file
    from src.imu.ipin import is_ipin_file
    from src.imu.phyphox import is_phyphox_dir

    p = Path(path)
    if p.is_dir():
        return "phyphox" if is_phyphox_dir(p) else None
    if is_ipin_file(p):
        return "ipin"
    if is_ilc_file(p):
        return "ilc"
    preset = detect_csv_preset(p)
    if preset:
        return preset
    return "csv" if _is_sensor_csv(p) else None


def recording_paths(folder: str | Path) -> list[Path]:
    """Recordings of ``folder``, sorted by name: phyphox sub-folders and the ``.txt``/``.csv``/``.tsv``
    files (plain or compressed) that :func:`recording_format` recognises; each other such file is
    skipped with a one-line warning on stderr (files of other types are ignored)."""
    from src.imu.phyphox import is_phyphox_dir

    root = Path(folder)
    if not root.is_dir():
        raise DataError(root, "not a folder")
    out = []
    for p in sorted(root.iterdir()):
        if p.is_dir() and is_phyphox_dir(p):
            out.append(p)
            continue
        if not p.is_file():
            continue
        name = p.name.lower()
        for suf in COMPRESSED_SUFFIXES:
            if name.endswith(suf):
                name = name[: -len(suf)]
        if name.endswith(_EXT):
            if recording_format(p) is None:
                print(f"warning: {p}: not a recording (no IPIN, ILC, phyphox or sensor-CSV content); skipped",
                      file=sys.stderr)
                continue
            out.append(p)
    if not out:
        raise DataError(root, "no recordings in the folder", "GetSensorData/ILC .txt[.xz], CSV files or phyphox folders")
    return out


def recordings_in(folder: str | Path, **load_kw: Any) -> Iterator[tuple[Path, Recording]]:
    """Load every recording of :func:`recording_paths` (auto-detected format)."""
    from src.imu.loader import load_recording

    for p in recording_paths(folder):
        yield p, load_recording(p, **load_kw)


def load_for_pdr(path: str | Path, format: str = "auto", **load_kw: Any) -> Recording:
    """:func:`~src.imu.loader.load_recording` requiring what PDR needs: :data:`PDR_REQUIRED` of a
    phone export (whose readers require a magnetometer too by default; without one ``heading_mode=auto``
    runs ``initial``), the CSV reader's own default (acc) of a CSV file; ``required=`` overrides."""
    from src.imu.loader import FORMATS, detect_format, load_recording

    fmt = detect_format(path) if format == "auto" else format
    if fmt in FORMATS and fmt != "csv":
        load_kw.setdefault("required", PDR_REQUIRED)
    return load_recording(path, format=fmt, **load_kw)


def _row(rec: Recording, res, method: str, mode: str) -> dict[str, Any]:
    ev = evaluate_pdr(res, rec)
    return {"warnings": list(res.meta.get("warnings", [])), "file": rec.name, "method": method, "heading_mode": res.heading_mode, "steps": res.n_steps,
            "gt_steps": ev.get("gt_steps"), "step_error_pct": ev.get("step_count_error_pct"), "distance_m": res.distance,
            "p50_m": float(np.median(ev["point_errors_m"])) if "point_errors_m" in ev else None,
            "p75_m": ev.get("p75_error_m"), "max_m": ev.get("max_error_m"), "errors_m": ev.get("point_errors_m", []),
            "loop_closure_m": ev.get("loop_closure_m"),
            "magnetometer_used": float(np.mean(res.alpha)) if res.alpha.size and rec.mag is not None else None}


def run_folder(folder: str | Path, cfg: PDRConfig, out_dir: str | Path, plot: bool = True,
               **load_kw: Any) -> dict[str, Any]:
    """Run the three methods on every recording of ``folder``; write ``pdr_folder.{json,md}`` and the CDF.

    ``load_kw`` are reader options for every file (``fs``, ``units``, ``layout``...; sensors required:
    :func:`load_for_pdr`). One walk's ground
    truth (:data:`PER_RECORDING_OPTIONS`: ``gt_steps``, ``gt_distance``) is refused with a one-line
    :class:`DataError`: each file keeps its own. ``gt_closed_loop=True`` (``closed_loop=true``) is a
    flag for all files (every walk ends where it began): no format records it, so it replaces nothing;
    it adds the loop closure to each row (``loop_closure_m``, a table column).

    ``pdr_folder_cdf.png`` is written when ``plot`` and some file has ground-truth points; otherwise a
    previous run's is removed (``rep["no_plot"]`` says why when ``plot`` asked for one). The three are
    replaced as one set (:func:`src.utils.io.output_set`): a run that fails or is interrupted while writing
    them leaves the previous run's files as they were."""
    for k in PER_RECORDING_OPTIONS:
        if load_kw.get(k) is not None:
            raise DataError(folder, f"{k}: one recording's ground truth, not applied to every file of a folder "
                                    f"(each keeps its own); run that file alone: recording=FILE {k}=...")
    rows: list[dict[str, Any]] = []
    for p in recording_paths(folder):
        rec = load_for_pdr(p, **load_kw)
        modes = [cfg.heading_mode]
        if rec.meta.get("gt_frame") == "floor_plan" and "gt_segment" not in modes:
            modes.append("gt_segment")
        for mode in modes:
            c = replace(cfg, heading_mode=mode)
            rows.append(_row(rec, run_pdr(rec, replace(c, use_mdr=False)), "PDR", mode))
            rows.append(_row(rec, run_pdr(rec, c), "MDR-PDR", mode))
            if rec.phone_orientation is not None:
                rows.append(_row(rec, run_phone_pdr(rec, c), "phone", mode))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary, counts = _summary(rows), _step_counts(rows)
    table = _markdown(rows, summary, counts)
    warnings = list(dict.fromkeys(w for r in rows for w in r["warnings"]))
    rep: dict[str, Any] = {"warnings": warnings, "rows": rows, "mean": summary, "step_count": counts, "table": table, "markdown": str(out_dir / "pdr_folder.md"),
                           "json": str(out_dir / "pdr_folder.json")}
    cdf = out_dir / "pdr_folder_cdf.png"
    # one set: a failure or Ctrl-C part-way keeps the previous run's table, JSON and CDF as they were; with no
    # figure this run, a previous run's CDF is removed at the end (it must not sit beside the new tables)
    with output_set(stale=[cdf] if not cdf.is_dir() else []) as stage:  # a folder of that name is not ours
        atomic_write_text(stage(out_dir / "pdr_folder.md"), table)
        atomic_write_json(stage(out_dir / "pdr_folder.json"), {"folder": str(folder), "config": cfg.to_dict(),
                                                               "rows": rows, "mean": summary, "step_count": counts})
        if plot and any(len(r["errors_m"]) for r in rows):
            rep["plot"] = str(_plot_cdf(rows, cdf, summary, write_to=stage(cdf)))
        elif plot:
            rep["no_plot"] = "no recording has ground-truth points: no error CDF written"
    return rep


def _by_method(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Rows grouped by ``"<method> [<heading mode>]"``, in order of first appearance."""
    out: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        out.setdefault(f"{r['method']} [{r['heading_mode']}]", []).append(r)
    return out


def _summary(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per method: the means over the files with ground-truth points."""
    out: dict[str, dict[str, float]] = {}
    for label, group in _by_method(rows).items():
        sel = [r for r in group if r["p75_m"] is not None]
        if sel:
            out[label] = {k: float(np.mean([r[k] for r in sel])) for k in ("steps", "distance_m", "p50_m", "p75_m", "max_m")}
            out[label]["files"] = len(sel)
    return out


def _step_counts(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per method: mean signed and mean absolute step-count error (%) over the files with a ground-truth count."""
    out: dict[str, dict[str, float]] = {}
    for label, group in _by_method(rows).items():
        e = [r["step_error_pct"] for r in group if r["gt_steps"] is not None]
        if e:
            out[label] = {"files": len(e), "error_pct": float(np.mean(e)), "abs_error_pct": float(np.mean(np.abs(e)))}
    return out


def _fmt(v: Any) -> str:
    return "-" if v is None else (f"{v:.2f}" if isinstance(v, float) else str(v))


def _markdown(rows: list[dict[str, Any]], summary: dict[str, dict[str, float]],
              counts: dict[str, dict[str, float]] | None = None) -> str:
    loop = any(r.get("loop_closure_m") is not None for r in rows)   # closed_loop=true: one more column
    head = "| file | method | heading | steps | true steps | step error (%) | distance (m) | p50 (m) | p75 (m) | max (m) |"
    lines = [head + (" loop closure (m) |" if loop else ""), "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"
             + ("---:|" if loop else "")]
    end = " |" if loop else ""
    for r in rows:
        err = "-" if r.get("step_error_pct") is None else f"{r['step_error_pct']:+.1f}"
        lines.append(f"| {r['file']} | {r['method']} | {r['heading_mode']} | {r['steps']} | {_fmt(r.get('gt_steps'))} | "
                     f"{err} | {_fmt(r['distance_m'])} | {_fmt(r['p50_m'])} | {_fmt(r['p75_m'])} | {_fmt(r['max_m'])} |"
                     + (f" {_fmt(r.get('loop_closure_m'))} |" if loop else ""))
    for k, s in summary.items():
        lines.append(f"| **mean over {int(s['files'])} files** | {k} | | {s['steps']:.1f} | | | {s['distance_m']:.2f} | "
                     f"{s['p50_m']:.2f} | {s['p75_m']:.2f} | {s['max_m']:.2f} |" + end)
    for k, c in (counts or {}).items():
        lines.append(f"| **step count over {int(c['files'])} files** | {k} | | | | {c['error_pct']:+.1f} "
                     f"(abs. {c['abs_error_pct']:.1f}) | | | | |" + end)
    return "\n".join(lines) + "\n"


def _cdf_label(method: str, mode: str, errors: np.ndarray, summary: dict[str, dict[str, float]]) -> str:
    """Legend entry of one curve: the curve is ALL points pooled, so its p75 is the pooled one; the table's
    p75 is the mean of the per-file p75s (:func:`_summary`), given next to it so the two are never confused.
    Both are numpy's linearly interpolated percentile, the one whose CDF :func:`_plot_cdf` draws (the pooled
    value is where the curve meets the dashed 0.75 line)."""
    label = f"{method} [{mode}]: p75 of all points {np.percentile(errors, 75):.2f} m"
    s = summary.get(f"{method} [{mode}]")
    if s is not None:
        label += f"; mean per-file p75 {s['p75_m']:.2f} m ({int(s['files'])} files)"
    return label


def _plot_cdf(rows: list[dict[str, Any]], path: Path, summary: dict[str, dict[str, float]] | None = None,
              write_to: Path | None = None) -> Path:
    """Error CDF of every method (all ground-truth points of all files pooled); legend: :func:`_cdf_label`.
    Each curve is :func:`src.utils.cdf.percentile_cdf` (sorted errors at ``i / (n - 1)``, joined by
    lines): the CDF that the legend's and the tables' interpolated p75 inverts, so the pooled p75 of the legend
    lies where the curve meets the dashed 0.75 line (the step CDF ``(i + 1) / n`` crossed it further right).
    Written to ``write_to`` (a staged name, :func:`src.utils.io.output_set`) when given, else ``path``;
    returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for key in dict.fromkeys((r["method"], r["heading_mode"]) for r in rows):
        e = np.sort(np.concatenate([r["errors_m"] for r in rows if (r["method"], r["heading_mode"]) == key] or [[]]))
        if e.size:
            x, f = percentile_cdf(e)
            ax.plot(x, f, label=_cdf_label(key[0], key[1], e, summary if summary is not None else _summary(rows)))
    ax.axhline(0.75, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("horizontal error at the ground-truth points (m)")
    ax.set_ylabel("fraction of points (linear between sorted errors)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="lower right", title_fontsize=6,
              title="p75: linear-interpolated percentile; the pooled one is where a curve meets the dashed line")
    try:
        fig.tight_layout()
        atomic_write_with(write_to or path, lambda p: fig.savefig(p, dpi=110))
    finally:
        plt.close(fig)
    return path
