"""A real walk with your own photos: ``python -m src.localize recording=IMU photos=DIR database=DIR``.

Chain (every part is the project's own code, as for the simulated walk)
----------------------------------------------------------------------
1. **IMU** -- any reader (:func:`src.imu.loader.load_recording`: IPIN, phyphox, CSV, ILC), as
   ``python -m src.pdr`` reads it; a CSV's columns by its header names (``acc_x``, ``gyr_x``,
   ``mag_x`` ...) or ``recorded.csv_layout``, its time unit ``recorded.time_unit``; gaps and source units
   by the top-level options of ``python -m src.pdr`` (``allow_gaps``, ``max_gap_s``, ``units``,
   ``acc_unit`` / ``gyr_unit`` / ``mag_unit``: :func:`src.imu.loader.reader_kwargs`). The gyroscope and
   the magnetometer are required (one line naming the recording without them) unless
   ``pdr.heading_mode`` is set to another mode than ``auto``, which would silently fall back to
   ``initial`` headings in an arbitrary frame.
2. **PDR** -- :func:`src.pdr.run_pdr` without (``PDR``) and with (``MDR-PDR``) magnetic disturbance
   rejection; headings are absolute (magnetometer + ``pdr.declination_deg``), so the track lives
   in the database's east/north frame once the start position is known. In a UTM frame (a
   ``name,east,north`` CSV in UTM, or ``@UTM`` names) north is grid north, not true north: set
   ``pdr.declination_deg`` to ``D - gamma``, where D is the magnetic declination and gamma the grid
   convergence at the site, positive east of the zone's central meridian lon0 in the northern
   hemisphere, ``gamma ~ atan(tan(lon - lon0) * sin(lat))`` (lon0 = 6 * zone - 183 deg; up to 2-3 deg
   near a zone edge, 17 m sideways over a 466 m walk). Latitude/longitude positions (CSV, EXIF GPS)
   give a true-north frame: ``D`` alone.
3. **Photo times** on the recording's clock: ``t = photo_time + clock_offset_s``, where
   ``photo_time`` is ``t`` of a CSV ``name, t`` (``recorded.photo_times``) or, by default, the
   EXIF ``DateTimeOriginal`` (Unix seconds, :func:`src.data.folders.exif_datetime`) minus
   ``recorded.recording_start`` (the wall-clock time of the recording's ``t = 0``).
4. **Retrieval** of every photo against the geotagged database folder
   (:mod:`src.retrieval.folder_search`, cached index): the positions of the top-``k`` database
   images that have a position, best first.
5. **Start** -- ``recorded.start_xy`` (+ ``start_t``, default the recording's start) or the first
   *confident fix*: the first photo whose voted reference position among its top ``fix_top`` (5)
   candidates (:func:`src.retrieval.voting.vote_details`, ``support_radius`` 10 m) is supported by
   at least ``min_support`` (3) of them; the walk starts there (earlier steps are dropped).
6. **Fusion** -- :func:`src.fusion.kalman.fuse` on MDR-PDR with the photos' candidate lists, once
   per fused method, as for the simulated walk (``methods``: ``PDR-VPR (top1)`` = without GES,
   ``PDR-VPR (voted)``, ``PDR-VPR (GES)`` with the paper's KF, ``PDR-VPR (EKF)`` = the filter
   chosen by ``fusion=``).

Outputs (``output`` or the run directory): ``recorded.json`` (trajectories, photos with their
times, top-5 and the candidate each fused method used), ``recorded.md`` (one row per method) and
``trajectory.png`` (tracks over the database positions, photo fixes marked). With
``recorded.truth`` (CSV ``t, east, north`` in the database frame) errors at those points are added
to the table.

The database frame: the database's own metres (``name,east,north`` CSV or ``@UTM`` names), or for
latitude/longitude positions (CSV, EXIF GPS) east/north metres around ``recorded.origin_wgs84``,
by default the first geotagged database image by name (so one more image that sorts first moves it:
set the origin when ``start_xy`` or ``truth`` are prepared for it). ``recorded.json`` records it
(``origin_wgs84``, ``frame``).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from src.utils.errors import DataError

__all__ = ["RecordedConfig", "photo_times", "confident_fix", "localize_recorded", "run", "DEFAULT_METHODS"]

#: the simulated walk's methods (name -> {"base": "paper" | "fusion", **FusionConfig overrides})
DEFAULT_METHODS: dict[str, dict[str, Any]] = {"PDR-VPR (top1)": {"base": "paper", "mode": "top1"},
                                              "PDR-VPR (voted)": {"base": "paper", "mode": "voted"},
                                              "PDR-VPR (GES)": {"base": "paper", "mode": "ges"},
                                              "PDR-VPR (EKF)": {"base": "fusion"}}
#: the files a recorded walk writes into its output folder
OUTPUT_FILES = ("recorded.json", "recorded.md", "trajectory.png")
TIMES_LAYOUT = "CSV header 'name,t' (seconds on the recording's clock, before clock_offset_s)"


@dataclass
class RecordedConfig:
    """Settings of the recorded-walk mode (``recorded.*`` in ``conf/localize.yaml``).

    Parameters
    ----------
    photo_times : CSV ``name, t``; None = EXIF ``DateTimeOriginal`` of each photo.
    recording_start : wall-clock time (ISO 8601, e.g. ``2024-05-01T10:15:03``; no zone = UTC, as
        EXIF times without an offset are read) of the recording's ``t = 0``; needed with EXIF times.
    clock_offset_s : added to every photo time (camera clock minus IMU clock correction).
    start_xy : (east, north) start in the database frame; None = first confident fix.
    start_t : time of ``start_xy`` on the recording's clock (default: the recording's first sample); only
        with ``start_xy`` (the first confident fix has its photo's time).
    min_support, fix_top, support_radius : confident fix = voted position of the top ``fix_top``
        candidates supported by ``min_support`` of them within ``support_radius`` m.
    k : candidates per photo (25).
    image_size : (H, W) for database images and photos (None = native).
    database_csv, cache_dir, index : as for ``python -m src.retrieve``.
    truth : optional CSV ``t, east, north`` (database frame) to score the methods.
    format : IMU reader (auto | ipin | phyphox | csv).
    csv_layout : CSV column map (a CSV recording only): a preset name (``oxford`` | ``xio``) or a mapping of
        :class:`src.imu.csvfile.CsvLayout` fields, e.g. ``{t: 0, acc: [1, 2, 3], gyr: [4, 5, 6], mag: [7, 8, 9]}``;
        None = a preset, else the header's column names, else time + accelerometer in columns 0-3.
    time_unit : unit of a CSV's time column (s | ms | us | ns); None = the layout's (s).
    origin_wgs84 : ``[lat, lon]`` of the database frame for latitude/longitude positions (as
        ``origin_wgs84`` of ``python -m src.retrieve``); None = the first geotagged database image.
    """

    photo_times: str | None = None
    recording_start: str | None = None
    clock_offset_s: float = 0.0
    start_xy: Sequence[float] | None = None
    start_t: float | None = None
    min_support: int = 3
    fix_top: int = 5
    support_radius: float = 10.0
    k: int = 25
    image_size: Sequence[int] | None = (120, 160)
    batch_size: int = 32
    database_csv: str | None = None
    cache_dir: str | None = None
    index: str = "exact"
    truth: str | None = None
    format: str = "auto"
    csv_layout: str | Mapping[str, Any] | None = None
    time_unit: str | None = None
    origin_wgs84: Sequence[float] | None = None

    @classmethod
    def from_cfg(cls, node: Mapping[str, Any] | None) -> "RecordedConfig":
        d = dict(node or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise DataError(None, f"recorded.{unknown[0]} is not a setting of the recorded walk "
                                  f"(known: {', '.join(sorted(names))})")
        return cls(**d)


def _parse_time(text: str, key: str) -> float:
    try:
        t = _dt.datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        raise DataError(None, f"{key}={text!r} is not an ISO date-time (e.g. 2024-05-01T10:15:03)") from None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.timezone.utc)
    return t.timestamp()


def photo_times(names: Sequence[str], paths: Sequence[str], cfg: RecordedConfig) -> np.ndarray:
    """Time of every photo on the recording's clock (s); see the module docstring. A CSV row names a photo by
    its path in the photo folder, or by its file name alone where that is unique among the rows and the photos."""
    from src.data.folders import _read_name_table, exif_datetime

    if cfg.photo_times:
        table, lines = _read_name_table(cfg.photo_times, {"t": ("t", "time", "timestamp")}, TIMES_LAYOUT)
        by_name: dict[str, float] = {}
        line_of: dict[str, int] = {}
        for lineno, n, t in zip(lines, table["name"], table["t"]):
            if n in by_name:   # never silently the last row's time
                raise DataError(cfg.photo_times, f"photo {n!r} has two rows (lines {line_of[n]} and {lineno}); keep "
                                                 "one", TIMES_LAYOUT)
            by_name[n], line_of[n] = t, lineno
        by_base: dict[str, list[float]] = {}
        for n, t in by_name.items():
            by_base.setdefault(n.rsplit("/", 1)[-1], []).append(t)
        photos_by_base: dict[str, list[str]] = {}
        for n in names:
            photos_by_base.setdefault(n.rsplit("/", 1)[-1], []).append(n)
        out = []
        for n in names:
            t = by_name.get(n)
            base = n.rsplit("/", 1)[-1]
            if t is None and base in by_base:   # a row by file name only: unique among the rows and the photos
                rows, same = len(by_base[base]), len(photos_by_base[base])
                if rows > 1 or same > 1:
                    raise DataError(cfg.photo_times, f"photo {n!r} has no row of its own and its file name {base!r} "
                                                     f"is not unique ({rows} row{'s' * (rows > 1)}, {same} "
                                                     f"photo{'s' * (same > 1)}); name the rows by the photos' "
                                                     "paths in the folder", TIMES_LAYOUT)
                t = by_base[base][0]
            if t is None:
                raise DataError(cfg.photo_times, f"photo {n!r} has no row", TIMES_LAYOUT)
            out.append(t)
        return np.asarray(out, dtype=np.float64) + float(cfg.clock_offset_s)
    t0 = None if cfg.recording_start is None else _parse_time(cfg.recording_start, "recorded.recording_start")
    out = []
    for n, p in zip(names, paths):
        t = exif_datetime(p)
        if t is None:
            from src.data.images import load_image

            load_image(p)   # an empty or broken file: its own line, not the advice for a photo without a date
            raise DataError(p, "photo has no EXIF DateTimeOriginal; give recorded.photo_times=CSV (name,t)")
        if t0 is None:
            raise DataError(None, "photo times come from EXIF (wall clock) but the recording's clock is relative: "
                                  "set recorded.recording_start=<ISO date-time of the recording's t=0> "
                                  "or give recorded.photo_times=CSV (name,t)")
        out.append(t - t0)
    return np.asarray(out, dtype=np.float64) + float(cfg.clock_offset_s)


def confident_fix(candidates: np.ndarray, min_support: int = 3, radius: float = 10.0, top: int = 5
                  ) -> np.ndarray | None:
    """Voted reference position of the top ``top`` of a ranked (K, 2) list if at least
    ``min_support`` of them lie within ``radius`` of it, else None."""
    from src.retrieval.voting import vote_details

    if len(candidates) == 0:
        return None
    v = vote_details(candidates, radius=radius, top=int(top))
    return v.position if v.support >= int(min_support) else None


def _candidates(pred_row: np.ndarray, db_xy: np.ndarray, has_pos: np.ndarray, k: int) -> np.ndarray:
    ids = [int(i) for i in pred_row if i >= 0 and has_pos[int(i)]][:k]
    return db_xy[ids] if ids else np.zeros((0, 2))


def _errors(t: np.ndarray, xy: np.ndarray, truth: np.ndarray) -> np.ndarray:
    from src.utils.trajectory import position_errors

    return position_errors(t, xy, truth[:, 0], truth[:, 1:3])


def localize_recorded(recording: str | Path, photos: str | Path, database: str | Path, model: Any,
                      cfg: RecordedConfig, fusion: Any, pdr: Any = None,
                      methods: Mapping[str, Mapping[str, Any]] | None = None, output: str | Path | None = None,
                      plots: bool = True, device: Any = "cpu", progress: bool = True,
                      reader: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Run the chain of the module docstring; returns the report (also written to ``output``). ``reader``: the
    IMU reader's options (``allow_gaps``, ``max_gap_s``, ``units``; :func:`src.imu.loader.reader_kwargs`)."""
    from src.data.folders import check_origin, load_folder, to_local
    from src.localization.semireal import trim_pdr
    from src.fusion.kalman import Observation, fuse
    from src.imu.loader import load_recording
    from src.localization.metrics import percentile
    from src.pdr import PDRConfig
    from src.pdr.pipeline import run_pdr_pair
    from src.retrieval.folder_search import extract, open_database, search_topk

    if cfg.start_t is not None and cfg.start_xy is None:
        raise DataError(None, f"recorded.start_t={cfg.start_t!r} needs recorded.start_xy (without it the walk "
                              "starts at the first confident fix, at that photo's time)")
    start_xy = None if cfg.start_xy is None else _start_xy(cfg.start_xy)
    origin_wgs84 = check_origin(cfg.origin_wgs84, "recorded.origin_wgs84")
    try:
        base = pdr if isinstance(pdr, PDRConfig) else PDRConfig.from_dict(dict(pdr or {}))
    except (TypeError, ValueError) as exc:
        raise DataError(None, f"pdr: {exc}") from None
    load_kw: dict[str, Any] = dict(reader or {})   # the reader's options, as python -m src.pdr passes them
    if cfg.csv_layout:
        load_kw["layout"] = cfg.csv_layout if isinstance(cfg.csv_layout, Mapping) else str(cfg.csv_layout)
    if cfg.time_unit:
        load_kw["time_unit"] = str(cfg.time_unit)
    rec = load_recording(str(recording), format=cfg.format, **load_kw)
    _check_heading_sensors(rec, recording, base)
    if cfg.start_t is not None:
        _start_time(cfg.start_t, rec.t)   # checked before the retrieval
    if methods is not None:
        from src.localization.methods import check_methods

        check_methods(fusion, methods)
    from src.localization.methods import note_both_tracks

    note_both_tracks(pdr)   # use_mdr=false: both tracks run anyway (one line on stderr)
    truth_all = _read_truth(cfg.truth) if cfg.truth else None
    db = load_folder(database, cfg.database_csv, what="database")
    origin = to_local(db, None, origin_wgs84)
    if origin_wgs84 is not None and origin is None:   # never a setting silently without effect
        raise DataError(db.root, f"recorded.origin_wgs84={list(origin_wgs84)} sets the frame of latitude/longitude "
                                 "positions, but the database's are metres (east/north or @UTM names), a frame of "
                                 "their own; drop recorded.origin_wgs84")
    frame = _frame(db, origin, origin_wgs84 is not None)
    has_pos = db.has_position
    if not has_pos.any():
        raise DataError(db.root, "no database image has a position (CSV name,east,north | name,lat,lon, "
                                 "@UTM names or EXIF GPS); a walk cannot be placed on it")
    print(db.summary("database"))
    if origin is not None:
        print(f"database frame: {frame}")
    ph = load_folder(photos, what="photos", positions=False)   # a times CSV may sit beside them
    t_photo = photo_times(ph.names, ph.paths, cfg)
    inside = (t_photo >= rec.t[0]) & (t_photo <= rec.t[-1])
    if not inside.any():
        raise DataError(ph.root, f"no photo time falls inside the recording ({rec.t[0]:.1f}..{rec.t[-1]:.1f} s; "
                                 f"photos {t_photo.min():.1f}..{t_photo.max():.1f} s); check clock_offset_s / "
                                 "recording_start")
    size = None if cfg.image_size is None else [int(v) for v in cfg.image_size]
    dbi = open_database(model, db, cfg.cache_dir, size, cfg.batch_size, device, index=cfg.index,
                        progress=progress)
    q_desc, q_ok = extract(model, ph.paths, size, cfg.batch_size, device, progress=progress, desc="photos")
    depth = int(min(len(db), cfg.k + int((~has_pos).sum())))
    pred, _ = search_topk(dbi, q_desc, q_ok, depth, device)
    cands = [_candidates(pred[j], db.xy, has_pos, cfg.k) for j in range(len(ph))]
    order = np.argsort(t_photo, kind="stable")
    usable = [int(j) for j in order if inside[j] and q_ok[j] and len(cands[j])]

    pdrs = run_pdr_pair(rec, base)
    start_photo = None
    if start_xy is not None:
        start_t = float(rec.t[0]) if cfg.start_t is None else _start_time(cfg.start_t, rec.t)
        how = "given"
    else:
        for j in usable:
            fix = confident_fix(cands[j], cfg.min_support, cfg.support_radius, cfg.fix_top)
            if fix is not None:
                start_photo, start_xy, start_t = j, fix, float(t_photo[j])
                break
        if start_photo is None:
            raise DataError(ph.root, f"no photo gives a confident fix (>= {cfg.min_support} of the top {cfg.fix_top} "
                                     f"within {cfg.support_radius:g} m); give recorded.start_xy=[east,north]")
        how = f"first confident fix (photo {ph.names[start_photo]})"
        print(f"start: {how} at ({start_xy[0]:.1f}, {start_xy[1]:.1f}) m, t = {start_t:.1f} s")
    trimmed = {n: trim_pdr(r, start_t, start_xy) for n, r in pdrs.items()}
    obs_j = [j for j in usable if t_photo[j] > start_t and j != start_photo]
    obs = [Observation(cands[j], t=float(t_photo[j])) for j in obs_j]
    traj: dict[str, dict[str, Any]] = {}
    for n, tr in trimmed.items():
        traj[n] = {"t": np.concatenate([[start_t], tr.step_t]), "xy": tr.xy}
    # a photo after the last step is never applied (fuse: obs_step -1); the same steps for every method
    step_t = trimmed["MDR-PDR"].step_t
    applied = np.searchsorted(step_t, [o.t for o in obs], side="left") < len(step_t)
    used: dict[str, list[int]] = {}
    from src.localization.ablation import fused_methods   # the {base: fusion} row named after its filter (PF)

    for name, spec in fused_methods(fusion, methods if methods is not None else DEFAULT_METHODS).items():
        fcfg = _method_config(fusion, spec, str(name))
        if fcfg is None:
            continue
        fr = fuse(trimmed["MDR-PDR"], obs, fcfg, start_t=start_t, alt=trimmed.get("PDR"))
        traj[name] = {"t": fr.t, "xy": fr.xy}
        used[name] = [int(r) for r in fr.used_rank]
        applied = np.asarray(fr.obs_step) >= 0
    truth = None
    if cfg.truth:
        truth = truth_all[truth_all[:, 0] >= start_t]
        if not len(truth):
            raise DataError(cfg.truth, f"no truth point at or after the start t={start_t:.1f} s",
                            "CSV header 't,east,north' with rows on the recording's clock")
    rows, methods_out = [], {}
    for name, tr in traj.items():
        xy = tr["xy"]
        m = {"steps": int(len(xy) - 1), "distance_m": float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1))),
             "end_xy": [float(v) for v in xy[-1]]}
        if name in used:
            m["updates"] = int(sum(r != -1 for r in used[name]))
        if truth is not None and len(truth):
            e = _errors(tr["t"], xy, truth)
            m.update(p50_m=percentile(e, 50.0), p75_m=percentile(e, 75.0), mean_m=float(np.mean(e)),
                     max_m=float(np.max(e)))
        methods_out[name] = m
    photos_out = []
    for j in range(len(ph)):
        item = {"name": ph.names[j], "t": float(t_photo[j]), "in_recording": bool(inside[j]),
                "top5": [{"name": db.names[int(i)], "position": [float(v) for v in db.xy[int(i)]]}
                         for i in pred[j][:5] if i >= 0 and has_pos[int(i)]]}
        if j in obs_j:
            k = obs_j.index(j)
            item["used_rank"] = {n: used[n][k] for n in used}
            if not applied[k]:
                item["after_last_step"] = True
        photos_out.append(item)
    report: dict[str, Any] = {
        "recording": str(recording), "photos": str(ph.root), "database": str(db.root),
        "start": {"how": how, "xy": [float(v) for v in start_xy], "t": start_t},
        "origin_wgs84": None if origin is None else [float(v) for v in origin], "frame": frame,
        "num_photos": len(ph), "num_observations": int(np.sum(applied)),
        "num_after_last_step": int(np.sum(~applied)), "index": {**dbi.info, "kind": dbi.kind},
        "fusion": dataclasses.asdict(fusion) if dataclasses.is_dataclass(fusion) else str(fusion),
        "methods": methods_out, "photos_detail": photos_out,
        "trajectories": {n: {"t": tr["t"].tolist(), "xy": tr["xy"].tolist()} for n, tr in traj.items()},
    }
    report["table"] = _table(report, truth is not None)
    if output is not None:
        from src.utils.io import atomic_write_json, atomic_write_text, output_set

        out = Path(output)
        # one set: the figure, JSON and table replace a previous run's together (a failed or interrupted run
        # keeps that set whole); a figure this run skips is removed (never an old one beside new tables)
        with output_set(stale=[out / n for n in OUTPUT_FILES]) as stage:
            if plots:
                _plot(stage(out / "trajectory.png"), traj, db.xy[has_pos],
                      np.array([cands[j][0] for j in obs_j]).reshape(-1, 2),
                      None if truth is None else truth[:, 1:3], start_xy,
                      f"{Path(str(recording)).name}: {len(obs)} photo fixes")
                report["trajectory_png"] = str(out / "trajectory.png")
            report["json"], report["md"] = str(out / "recorded.json"), str(out / "recorded.md")
            atomic_write_json(stage(out / "recorded.json"), report)
            atomic_write_text(stage(out / "recorded.md"), report["table"] + "\n")
    report["_traj"] = traj
    return report


def _method_config(fusion: Any, spec: Mapping[str, Any] | None, name: str | None = None) -> Any:
    """The FusionConfig of one method, as the simulated walk builds it
    (:func:`src.localization.methods.method_config`)."""
    from src.localization.methods import method_config

    return method_config(fusion, spec, name)


def _check_heading_sensors(rec: Any, recording: Any, pdr: Any) -> None:
    """The gyroscope and magnetometer the walk's absolute headings need: without one, ``heading_mode=auto``
    would run ``initial`` headings (the first step due east, an arbitrary frame) or stop after the retrieval;
    one line naming the recording instead (another ``pdr.heading_mode`` is the user's choice)."""
    missing = [name for key, name in (("gyr", "gyroscope"), ("mag", "magnetometer")) if getattr(rec, key) is None]
    if not missing or pdr.heading_mode != "auto":
        return
    how = ""
    if (getattr(rec, "meta", None) or {}).get("reader") == "csv":
        how = ("; a CSV's sensor columns come from its header names (acc_x, gyr_x, mag_x, ...), else time and "
               "accelerometer in columns 0-3 are read: map the others with recorded.csv_layout={t: 0, acc: [1, 2, 3], "
               "gyr: [4, 5, 6], mag: [7, 8, 9]}")
    raise DataError(recording, f"the recording has no {' and no '.join(missing)}{how}; the walk needs absolute "
                               "headings (gyroscope + magnetometer + pdr.declination_deg) to lie in the database's "
                               "east/north frame (pdr.heading_mode=initial walks in an arbitrary frame)")


def _frame(db: Any, origin: Sequence[float] | None, given: bool) -> str:
    """The database frame in words (see the module docstring), for recorded.json."""
    if origin is None:
        return "the database's own metres (east/north as given)"
    where = ("recorded.origin_wgs84" if given else
             f"the first geotagged database image {db.names[list(db.kind).index('ll')]} (recorded.origin_wgs84 "
             "sets it)")
    return f"local east/north metres around {origin[0]:.7f}, {origin[1]:.7f} ({where})"


def _start_time(value: Any, t: np.ndarray) -> float:
    """``recorded.start_t`` checked against the recording's time span ``t[0] <= start_t < t[-1]``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and float(t[0]) <= v < float(t[-1])):
        raise DataError(None, f"recorded.start_t={value!r} lies outside the recording "
                              f"({float(t[0]):.1f}..{float(t[-1]):.1f} s)")
    return v


def _start_xy(value: Any) -> np.ndarray:
    """``recorded.start_xy`` checked up front: ``[east, north]``, two finite numbers."""
    try:
        xy = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        xy = np.full(3, np.nan)
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise DataError(None, f"recorded.start_xy={value!r} is not [east, north] (two finite numbers, metres in the "
                              "database frame)")
    return xy


def _read_truth(path: str) -> np.ndarray:
    from src.data.folders import _EAST_COLS, _NORTH_COLS, _csv_rows

    p = Path(path)
    if not p.is_file():
        raise DataError(p, "truth CSV not found", "CSV header 't,east,north'")
    rows = [(line, r) for line, r in _csv_rows(p, "CSV header 't,east,north'") if r]   # UTF-8, one line if not
    head = [h.strip().lower() for h in rows[0][1]] if rows else []
    try:
        it, ie = head.index("t"), next(head.index(c) for c in _EAST_COLS if c in head)
        inn = next(head.index(c) for c in _NORTH_COLS if c in head)
    except (ValueError, StopIteration):
        raise DataError(p, f"header {rows[0][1] if rows else []} lacks t / east / north",
                        "CSV header 't,east,north'") from None
    out = []
    for line, r in rows[1:]:
        try:
            v = [float(r[it]), float(r[ie]), float(r[inn])]
        except (ValueError, IndexError):
            raise DataError(p, f"line {line}: not three numbers t,east,north") from None
        if not all(np.isfinite(v)):
            raise DataError(p, f"line {line}: t,east,north = {r[it]},{r[ie]},{r[inn]} is not finite (NaN / inf)")
        out.append(v)
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)


def _table(report: Mapping[str, Any], scored: bool) -> str:
    head = "| method | steps | distance (m) | updates |" + (" p50 (m) | p75 (m) | max (m) |" if scored else "")
    sep = "|---|---:|---:|---:|" + ("---:|---:|---:|" if scored else "")
    lines = [head, sep]
    for name, m in report["methods"].items():
        row = f"| {name} | {m['steps']} | {m['distance_m']:.1f} | {m.get('updates', '–')} |"
        if scored:
            row += f" {m['p50_m']:.2f} | {m['p75_m']:.2f} | {m['max_m']:.2f} |"
        lines.append(row)
    s = report["start"]
    lines += ["", f"Start: {s['how']} at ({s['xy'][0]:.1f}, {s['xy'][1]:.1f}) m, t = {s['t']:.1f} s; "
                  f"{report['num_observations']} of {report['num_photos']} photos fused"
                  + (f" ({report['num_after_last_step']} after the last step, not fused)."
                     if report.get("num_after_last_step") else ".")]
    return "\n".join(lines)


def _plot(path: Path, traj: Mapping[str, Mapping[str, np.ndarray]], db_xy: np.ndarray, fixes: np.ndarray,
          truth_xy: np.ndarray | None, start_xy: np.ndarray, title: str) -> Path:
    from src.localization.plots import _figure, finish_plan_view

    plt = _figure()
    fig, ax = plt.subplots(figsize=(6.4, 6.4))
    try:
        ax.scatter(db_xy[:, 0], db_xy[:, 1], s=6, c="0.75", label="database images", zorder=1)
        if truth_xy is not None and len(truth_xy):
            ax.plot(truth_xy[:, 0], truth_xy[:, 1], "k--", lw=1.0, label="truth", zorder=2)
        for name, tr in traj.items():
            ax.plot(tr["xy"][:, 0], tr["xy"][:, 1], lw=1.3, label=name, zorder=3)
        if len(fixes):
            ax.scatter(fixes[:, 0], fixes[:, 1], marker="s", facecolors="none", edgecolors="r", s=40, zorder=4,
                       label="photo top-1")
        ax.scatter([start_xy[0]], [start_xy[1]], marker="*", s=120, c="k", zorder=5, label="start")
        ax.set_aspect("equal", adjustable="datalim")
        finish_plan_view(fig, ax, path, title)
    finally:
        plt.close(fig)
    return Path(path)


def run(cfg: Any) -> dict[str, Any]:
    """Entry of ``python -m src.localize recording=IMU photos=DIR database=DIR`` (composed config)."""
    from omegaconf import OmegaConf

    from src.localization.cli import _build
    from src.retrieval.folder_search import device_of, load_model

    for key in ("recording", "photos", "database"):
        if not cfg.get(key):
            raise DataError(None, f"config value '{key}' is required for a recorded walk "
                                  "(recording=IMU_FILE photos=FOLDER database=FOLDER)")
    from src.utils.validate import check_output_dir

    out = check_output_dir(cfg)
    rcfg = RecordedConfig.from_cfg(OmegaConf.to_container(cfg.recorded, resolve=True) if cfg.get("recorded") else {})
    device = device_of(str(cfg.get("device", "auto") or "auto"))
    from src.localization.cli import flag

    plots = flag(cfg, "plots")   # checked before any work (a string such as no is an error, not true)
    from src.imu.loader import reader_kwargs

    reader = reader_kwargs(cfg)  # allow_gaps, max_gap_s, units / acc_unit ...: before the model loads
    model = load_model(cfg.get("ckpt_path"), device)
    fusion = _build(cfg, "fusion")
    from src.localization.fix_noise import apply_fix_std, resolve_fix_std

    std, note = resolve_fix_std(cfg.get("fix_std"), "recorded")
    fusion = apply_fix_std(fusion, std)
    print(note)
    pdr = OmegaConf.to_container(cfg.pdr, resolve=True) if cfg.get("pdr") else {}
    methods = OmegaConf.to_container(cfg.methods, resolve=True) if cfg.get("methods") else None
    rep = localize_recorded(cfg.recording, cfg.photos, cfg.database, model, rcfg, fusion, pdr, methods, out,
                            plots=plots, device=device, reader=reader)
    print(rep["table"])
    for k in ("json", "md", "trajectory_png"):
        if k in rep:
            print(f"{k}: {rep[k]}")
    return rep

