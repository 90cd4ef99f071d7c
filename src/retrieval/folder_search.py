"""Retrieval against a user's own folder of (geotagged) database images.

:func:`retrieve_folders` is the logic of ``python -m src.retrieve``: list the database and query
images (:mod:`src.data.folders`), load or build the database index (:mod:`src.retrieval.index`),
extract the query descriptors, search the top-k, and write

* ``retrieval.csv`` -- one row per (query, rank): ``query, rank, name, distance, east, north``
  (+ ``lat, lon`` when the positions came as latitude/longitude, + ``correct`` when the query has
  a position); east/north in metres to the millimetre, lat/lon as in ``retrieval.json`` (every digit);
  lat/lon are each database image's own, as read (CSV or EXIF GPS), never converted back from the
  local east/north plane;
* ``retrieval.json`` -- the same per query, plus the settings, the index information, Recall@N and
  the database images left out as unreadable with ``on_error=skip`` (``num_db_readable``, ``db_skipped``);
* ``grids/<query>.png`` (sub-folders joined by ``__``; distinct per query, each result names its ``grid``) -- the query and its top-5, framed green / red (within / beyond
  ``pos_thr`` of the query) when the query has a position, blue otherwise, grey where the database
  image has no position. A rerun into the same folder removes the previous run's grids that this run
  does not write (all of them with ``grids=False``): the grids its ``retrieval.json`` names, never other
  files in ``grids/``. Names are cut at :data:`GRID_NAME_MAX` UTF-8 bytes (with a hash of the whole name); a grid
  that cannot be written (no space left ...) drops every grid of the run with one ``[warn]`` line, and the CSV and
  JSON are written all the same.

The outputs are replaced as one set (:func:`src.utils.io.output_set`): a run that fails or is interrupted
while writing them leaves the previous run's files as they were (and no empty ``grids/`` or output folder).

Recall@N is computed over the queries that have a position (database images without one are
never correct).
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from src.data.folders import ImageFolder, load_folder, to_local
from src.retrieval.evaluation import AllSkipped
from src.retrieval.index import CACHE_DIRNAME, DatabaseIndex, load_or_build
from src.utils.errors import DataError
from src.utils.io import atomic_path, atomic_write_json, atomic_write_text, output_set

__all__ = ["load_model", "open_database", "extract", "search_topk", "retrieve_folders", "query_grid"]

BLUE = (60, 110, 230)


def load_model(ckpt_path: str | Path | None, device: str | torch.device = "cpu") -> torch.nn.Module:
    """The descriptor model of a ``python -m src.train`` checkpoint (eval mode, on ``device``)."""
    from src.models.place_model import load_place_model

    if ckpt_path in (None, "", "null"):
        raise DataError(None, "ckpt_path is required: a checkpoint of `python -m src.train` (e.g. "
                              "logs/train/runs/<run>/checkpoints/last.ckpt; `make demo` writes one)")
    return load_place_model(Path(str(ckpt_path)).expanduser()).to(torch.device(device)).eval()


def device_of(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def extract(model: torch.nn.Module, paths: Sequence[str], image_size: Sequence[int] | None, batch_size: int = 32,
            device: str | torch.device = "cpu", num_workers: int = 0, on_error: str = "raise",
            progress: bool = True, desc: str = "descriptors") -> tuple[np.ndarray, np.ndarray]:
    """(descriptors (n, D) float32, valid (n,) bool) through the evaluation's extraction code."""
    from src.data.images import make_transform
    from src.retrieval.evaluation import extract_descriptors

    if len(paths) == 0:
        return np.zeros((0, 0), np.float32), np.zeros(0, bool)
    return extract_descriptors(model, list(paths), make_transform(image_size), batch_size=batch_size,
                               device=device, num_workers=num_workers, on_error=on_error, progress=progress,
                               desc=desc, return_valid=True)


def open_database(model: torch.nn.Module, db: ImageFolder, cache_dir: str | Path | None = None,
                  image_size: Sequence[int] | None = (120, 160), batch_size: int = 32,
                  device: str | torch.device = "cpu", num_workers: int = 0, index: str = "exact",
                  index_params: dict | None = None, rebuild: bool = False, on_error: str = "raise",
                  progress: bool = True, log: Callable[[str], None] = print) -> DatabaseIndex:
    """Load or build the cached index of a database folder (see :mod:`src.retrieval.index`).

    With ``on_error="skip"`` the unreadable images are left out of the search and counted in one line
    (on a cache hit too); none readable at all is an error naming the folder."""
    cache = Path(cache_dir) if cache_dir else db.root / CACHE_DIRNAME
    size = None if image_size is None else [int(v) for v in image_size]

    def _extract(paths: list[str]) -> tuple[np.ndarray, np.ndarray]:
        return extract(model, paths, size, batch_size, device, num_workers, on_error, progress,
                       desc=f"indexing {len(paths)} database images")

    none = f"none of the {len(db)} database images could be read (on_error=skip skipped every one)"
    try:   # a shared cache_dir holds one cache file per database folder (scope)
        dbi = load_or_build(model, db.paths, db.names, cache, _extract, {"image_size": size}, kind=index,
                            index_params=index_params, rebuild=rebuild, log=log, require_all=on_error == "raise",
                            scope=db.root if cache_dir else None)
    except AllSkipped:
        raise DataError(db.root, none) from None
    n_bad = int(len(dbi.valid) - dbi.valid.sum())
    if n_bad and n_bad == len(dbi.valid):
        raise DataError(db.root, none)
    if n_bad:
        bad = [db.names[i] for i in np.flatnonzero(~dbi.valid)]
        log(f"database: {n_bad} of {len(db)} images unreadable, skipped (not searched): " + ", ".join(bad[:5])
            + (f", ... ({n_bad - 5} more)" if n_bad > 5 else ""))
    return dbi


def search_topk(dbi: DatabaseIndex, q_desc: np.ndarray, q_valid: np.ndarray, k: int,
                device: str | torch.device | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(pred (M, k) int64 database indices, ``-1`` = none; dist (M, k) float32 squared L2)."""
    m = len(q_valid)
    pred = np.full((m, k), -1, np.int64)
    dist = np.full((m, k), np.inf, np.float32)
    qi = np.flatnonzero(q_valid)
    if len(qi):
        dev = torch.device(device) if device is not None else None
        d, i = dbi.search(q_desc[qi], k, device=dev if dev is not None and dev.type == "cuda" else None)
        pred[qi, :i.shape[1]], dist[qi, :d.shape[1]] = i, d
    return pred, dist


def query_grid(query_path: str, db_paths: Sequence[str], pred: np.ndarray, correct: np.ndarray | None,
               has_pos: np.ndarray, k: int = 5, thumb: tuple[int, int] = (96, 128)) -> np.ndarray:
    """(H, W, 3) uint8 RGB row: the query (light frame) then its top-``k``, framed green/red when
    the query position is known, blue when it is not, grey for a database image without position."""
    from src.retrieval.visualize import GREEN, GREY, RED, _framed, _thumb

    border, gap = 4, 4
    th, tw = thumb
    cells = [_framed(_thumb(query_path, thumb), (200, 200, 200), border)]
    for j in range(min(k, len(pred))):
        i = int(pred[j])
        if i < 0:
            cells.append(_framed(_thumb(None, thumb), GREY, border))
            continue
        if not has_pos[i]:
            color = GREY
        elif correct is None:
            color = BLUE
        else:
            color = GREEN if correct[j] else RED
        cells.append(_framed(_thumb(db_paths[i], thumb), color, border))
    h = th + 2 * border
    spacer = np.full((h, gap, 3), 255, np.uint8)
    row = [cells[0], np.full((h, 3 * gap, 3), 255, np.uint8)]
    for c in cells[1:]:
        row += [c, spacer]
    return np.concatenate(row[:-1] if len(cells) > 1 else row, axis=1)


GRID_NAME_MAX = 120  #: bytes (UTF-8) of a grid file name before ``.png`` (file systems allow 255 bytes a name)


def _safe_name(name: str, max_len: int = GRID_NAME_MAX) -> str:
    """A file name for ``name`` (sub-folders joined by ``__``); long names are cut and end in a short hash.

    ``max_len`` counts UTF-8 bytes, not characters (a CJK character is 3 bytes: 120 of them would pass the
    255-byte limit of a file name); the cut never splits a character, and the hash is of the whole ``name``,
    so two long names that share their start keep distinct files."""
    safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name.replace("/", "__"))
    raw = safe.encode("utf-8")
    if len(raw) > max_len:
        import hashlib

        head = raw[: max(0, max_len - 9)].decode("utf-8", errors="ignore")
        safe = head + "_" + hashlib.sha1(name.encode("utf-8", errors="surrogateescape")).hexdigest()[:8]
    return safe


def _grid_names(names: Sequence[str]) -> list[str]:
    """One distinct ``grids/`` file name per query name (``a.jpg`` / ``a.png`` and ``sub/x`` / ``sub__x`` differ)."""
    out, used = [], set()
    for n in names:
        cand = f"{_safe_name(n.rsplit('.', 1)[0])}.png"      # the name without its extension, as a rule
        if cand in used:
            cand = f"{_safe_name(n)}.png"                      # ... with it where two queries differ only there
        base, i = cand[:-4], 1
        while cand in used:
            i += 1
            cand = f"{base}~{i}.png"
        used.add(cand)
        out.append(cand)
    return out


def _write_png(path: Path, rgb: np.ndarray, shown: Path | None = None) -> None:
    """``rgb`` as a PNG at ``path`` (atomically); an error names ``shown`` (the final name of a staged path)."""
    import cv2

    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise DataError(shown or path, "cannot write the image")


def _fmt_m(v: float) -> str:
    """Metres to the millimetre (a UTM northing keeps its metres; ``-0.000`` is written ``0.000``)."""
    return "" if not np.isfinite(v) else f"{round(float(v), 3) + 0.0:.3f}"


def _fmt_deg(v: float) -> str:
    """Degrees with every digit, as ``retrieval.json`` has them (``repr`` of the float)."""
    return "" if not np.isfinite(v) else repr(float(v))


def _previous_grids(out: Path, gdir: Path) -> list[Path]:
    """The grid PNGs the previous run into ``out`` wrote (the ``grid`` names of its ``retrieval.json``), so a
    rerun replaces them; other files in ``grids/`` (a user's figures) are never touched. Bare names only."""
    try:
        prev = json.loads((out / "retrieval.json").read_text(encoding="utf-8"))
        names = {r.get("grid") for r in prev.get("results", []) if isinstance(r, dict)}
    except (OSError, ValueError, AttributeError, TypeError):
        return []
    return sorted(gdir / n for n in names
                  if isinstance(n, str) and n.endswith(".png") and n == Path(n).name and (gdir / n).is_file())


def _stage_grids(stage: Callable, gdir: Path, qf: ImageFolder, db: ImageFolder, pred: np.ndarray,
                 correct: np.ndarray, q_has: np.ndarray, db_has: np.ndarray, results: list[dict], grid_k: int,
                 max_grids: int, timings: dict[str, float], log: Callable[[str], None]) -> bool:
    """Write the grids of the first ``max_grids`` queries into ``output_set`` staging (``stage``) and name each
    in its result (``grid``). The grids are a view of the results, not the results: a grid that cannot be
    written (no space left, a file-system limit) drops every staged grid with one warning line, and the run
    still writes its CSV and JSON (False is returned; no result names a grid). An interrupt propagates."""
    t4 = time.perf_counter()
    n_grid = min(len(qf), int(max_grids))
    gnames = _grid_names(qf.names[:n_grid])
    try:
        for qi in range(n_grid):
            img = query_grid(qf.paths[qi], db.paths, pred[qi], correct[qi] if q_has[qi] else None, db_has, grid_k)
            _write_png(stage(gdir / gnames[qi]), img, shown=gdir / gnames[qi])
            results[qi]["grid"] = gnames[qi]
    except (OSError, DataError) as exc:
        for qi in range(n_grid):
            with contextlib.suppress(OSError):   # nothing staged under a name the file system refused
                stage.discard(gdir / gnames[qi])
            results[qi].pop("grid", None)
        log(f"[warn] grids not written ({exc}); retrieval.csv and retrieval.json are written without them")
        return False
    timings["grids_s"] = round(time.perf_counter() - t4, 3)
    return True


def retrieve_folders(model: torch.nn.Module, database: str | Path, queries: str | Path, k: int = 25,
                     output_dir: str | Path = "retrieval", image_size: Sequence[int] | None = (120, 160),
                     batch_size: int = 32, device: str | torch.device = "cpu", num_workers: int = 0,
                     cache_dir: str | Path | None = None, index: str = "exact", index_params: dict | None = None,
                     rebuild: bool = False, database_csv: str | Path | None = None,
                     queries_csv: str | Path | None = None, origin_wgs84: Sequence[float] | None = None,
                     pos_thr: float = 25.0, recall_ns: Sequence[int] = (1, 5, 10, 20, 25), grids: bool = True,
                     grid_k: int = 5, max_grids: int = 100, on_error: str = "raise", progress: bool = True,
                     log: Callable[[str], None] = print) -> dict[str, Any]:
    """Top-``k`` database images of every query; writes CSV, JSON and grids to ``output_dir``.

    Returns the report (``results`` per query, ``recall`` or None, ``index`` info, ``timings_s``
    and the output paths); ``predictions`` / ``distances`` hold the (M, k) arrays. ``recall`` is
    over the ``num_queries_scored`` queries that have a position and could be read
    (``on_error="skip"`` leaves unreadable ones out; ``num_queries_with_position`` counts them).
    """
    from src.data.ground_truth import correct_by_distance
    from src.retrieval.recall import recall_from_correct

    timings: dict[str, float] = {}
    if isinstance(k, bool) or int(k) != k or int(k) < 1:
        raise DataError(None, f"k must be a whole number >= 1 (candidates per query), got {k!r}")
    k = int(k)
    try:
        pos_thr = float(pos_thr)
    except (TypeError, ValueError):
        raise DataError(None, f"pos_thr must be a finite distance > 0 (m), got {pos_thr!r}") from None
    if not (math.isfinite(pos_thr) and pos_thr > 0):  # a negative radius squared scored every query right
        raise DataError(None, f"pos_thr must be a finite distance > 0 (m), got {pos_thr!r}")
    if not recall_ns or any(isinstance(n, bool) or int(n) != n or int(n) < 1 for n in recall_ns):
        raise DataError(None, f"recall_ns must be whole numbers >= 1, got {list(recall_ns)!r}")
    t0 = time.perf_counter()
    db = load_folder(database, database_csv, what="database")
    qf = load_folder(queries, queries_csv, what="queries")
    origin = to_local(db, qf, origin_wgs84)
    log(db.summary("database"))
    log(qf.summary("queries"))
    timings["list_s"] = round(time.perf_counter() - t0, 3)
    t1 = time.perf_counter()
    dbi = open_database(model, db, cache_dir, image_size, batch_size, device, num_workers, index, index_params,
                        rebuild, on_error, progress, log)
    timings["index_s"] = round(time.perf_counter() - t1, 3)
    t2 = time.perf_counter()
    size = None if image_size is None else [int(v) for v in image_size]
    try:
        q_desc, q_valid = extract(model, qf.paths, size, batch_size, device, num_workers, on_error, progress,
                                  desc="queries")
    except AllSkipped:   # on_error=skip and no query readable: each is written with readable: false
        log(f"queries: none of the {len(qf)} query images could be read (skipped); no results")
        q_desc, q_valid = np.full((len(qf), 0), np.nan, np.float32), np.zeros(len(qf), bool)
    if dbi.valid.any() and q_valid.any() and q_desc.shape[1] != dbi.descriptors.shape[1]:
        raise DataError(dbi.path, f"cached descriptors are {dbi.descriptors.shape[1]}-D, the model gives "
                                  f"{q_desc.shape[1]}-D; delete the cache or pass rebuild=true")
    timings["queries_s"] = round(time.perf_counter() - t2, 3)
    t3 = time.perf_counter()
    pred, dist = search_topk(dbi, q_desc, q_valid, k, device)
    timings["search_s"] = round(time.perf_counter() - t3, 3)
    q_has, db_has = qf.has_position, db.has_position
    correct = correct_by_distance(pred, db.xy, qf.xy, pos_thr)
    recall = None
    scored = np.flatnonzero(q_has & q_valid)
    if len(scored) and db_has.any():
        ns = [n for n in recall_ns if n <= k] or [k]
        recall = recall_from_correct(correct[scored], ns)
    latlon = None
    if origin is not None:   # each database image's own lat/lon as read (not back from the plane); NaN: none
        latlon = np.where((np.array(db.kind) == "ll")[:, None], db.raw, np.nan)
    out = Path(output_dir)
    results = []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["query", "rank", "name", "distance", "east", "north"] + (["lat", "lon"] if latlon is not None else [])
               + ["correct"])
    for qi, qname in enumerate(qf.names):
        top = []
        for r in range(k):
            i = int(pred[qi, r])
            if i < 0:
                break
            xy = db.xy[i]
            item = {"rank": r + 1, "name": db.names[i], "distance": float(dist[qi, r]),
                    "position": None if not db_has[i] else [float(xy[0]), float(xy[1])],
                    "correct": bool(correct[qi, r]) if q_has[qi] and db_has[i] else None}
            if latlon is not None and np.isfinite(latlon[i]).all():
                item["lat_lon"] = [float(latlon[i, 0]), float(latlon[i, 1])]
            top.append(item)
            row = [qname, r + 1, db.names[i], f"{dist[qi, r]:.6g}", _fmt_m(xy[0]), _fmt_m(xy[1])]
            if latlon is not None:
                row += [_fmt_deg(latlon[i, 0]), _fmt_deg(latlon[i, 1])]
            row.append("" if item["correct"] is None else int(item["correct"]))
            w.writerow(row)
        qpos = None if not q_has[qi] else [float(qf.xy[qi, 0]), float(qf.xy[qi, 1])]
        results.append({"query": qname, "position": qpos, "readable": bool(q_valid[qi]), "top": top})
    report: dict[str, Any] = {
        "database": str(db.root), "queries": str(qf.root), "k": k, "image_size": size,
        "num_db": len(db), "num_db_with_position": int(db_has.sum()),
        "num_db_readable": int(dbi.valid.sum()),   # searched; the others (on_error=skip) are in db_skipped
        "db_skipped": [db.names[i] for i in np.flatnonzero(~dbi.valid)], "num_queries": len(qf),
        "num_queries_with_position": int(q_has.sum()),
        "num_queries_scored": int(len(scored)) if recall is not None else 0,  # the base of recall: positioned, readable
        "pos_thr_m": float(pos_thr), "origin_wgs84": origin,
        "frame": "local east/north metres" + (" around origin_wgs84" if origin else " (as given)"),
        "index": {**dbi.info, "kind": dbi.kind}, "recall": recall, "results": results,
    }
    gdir = out / "grids"
    old_grids = _previous_grids(out, gdir)   # only the grids a previous run into ``out`` wrote, never other PNGs
    new_dirs = [d for d in (gdir, out) if not os.path.lexists(d)]   # created by this run: removed if left empty
    grids_written = False
    try:
        # one set: a failure or Ctrl-C part-way keeps the previous run's grids, CSV and JSON as they were
        with output_set(stale=old_grids) as stage:  # the old grids this run does not write are removed at the end
            if grids:
                grids_written = _stage_grids(stage, gdir, qf, db, pred, correct, q_has, db_has, results, grid_k,
                                             max_grids, timings, log)
                if grids_written:
                    report["grids"] = str(gdir)
            report["timings_s"] = timings
            report["csv"], report["json"] = str(out / "retrieval.csv"), str(out / "retrieval.json")
            atomic_write_text(stage(out / "retrieval.csv"), buf.getvalue())
            atomic_write_json(stage(out / "retrieval.json"), report)
    except BaseException:
        for d in new_dirs:   # no empty grids/ (or output folder) left behind by a run that wrote nothing
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    if not grids_written:
        with contextlib.suppress(OSError):
            gdir.rmdir()  # the grids folder too when the old grids were all it held
    report["predictions"], report["distances"], report["db_folder"], report["query_folder"] = pred, dist, db, qf
    return report
