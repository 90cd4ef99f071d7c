"""Dataset writer: the synthetic city in the Pitts30k and Places365 (torchvision) layouts.

Output under ``root``::

    manifest.json                         full generation config, its hash, counts, conventions
    datasets/synthetic_{train,val,test}.mat   NetVLAD dbStruct (10 fields, written by save_dbstruct)
    database/{split}/{i//1000:03d}/{i:06d}_yaw{k:02d}.jpg       12 yaw cutouts per place, by day
    queries_real/{split}/{j//1000:03d}/{j:06d}_{condition}.jpg  condition = day | sunset | night
    meta/{split}.json                     poses of every image (x east, y north, yaw, pitch ...)
    places365/categories_places365.txt    "/b/brick_row 0"
    places365/places365_train_standard.txt  "/b/brick_row/00000001.jpg 0"
    places365/places365_val.txt           "Places365_val_00000001.jpg 3"
    places365/data_256/<letter>/<category>/00000001.jpg   (+ symlink data_256_standard -> data_256)
    places365/val_256/Places365_val_00000001.jpg

``dbImageFns`` are relative to ``root`` and ``qImageFns`` relative to ``root/queries_real``, as
in Pitts30k. UTM values are local metres plus :data:`~.config.UTM_OFFSET` (585000 E, 4477000 N).
Splits come from disjoint districts of one city. Everything is deterministic from the
config (same seed and knobs -> byte-identical images and .mat files).
"""
from __future__ import annotations

import contextlib
import glob
import json
import multiprocessing as mp
import os
import shutil
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from src.data.dbstruct import DbStruct, save_dbstruct
from src.utils.errors import DataError
from src.utils.io import TMP_PREFIX, atomic_write_bytes, atomic_write_json, atomic_write_text

from . import styles as st
from .city import SPLITS, Pose, SyntheticCity
from .config import CONDITIONS, GENERATOR_VERSION, RUNTIME_KEYS, UTM_OFFSET, config_hash, make_config
from .effects import Effects, sample_effects, sample_pedestrians

MANIFEST = "manifest.json"
QUERIES_DIR = "queries_real"
CONDITION_PATTERN = r"_(day|sunset|night)\.[a-z]+$"
_MAT_HEADER = b"MATLAB 5.0 MAT-file, Platform: posix, written by src.data.synthetic (deterministic header)"

_WORKER_CITY: SyntheticCity | None = None


# ---------------------------------------------------------------------------------- tasks
def _task_seed(cfg_seed: int, *parts: int) -> int:
    return int(np.random.SeedSequence([cfg_seed, *parts]).generate_state(1)[0])


def _split_rng(seed: int, split: str, what: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, SPLITS.index(split), what]))


def _condition_list(mix: Mapping[str, float], n: int, rng: np.random.Generator) -> list[str]:
    """Exactly proportional (largest remainder) condition labels, shuffled."""
    names = [c for c in CONDITIONS if mix.get(c, 0) > 0]
    w = np.array([mix[c] for c in names], dtype=np.float64)
    w /= w.sum()
    raw = w * n
    cnt = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - cnt), kind="stable")[: n - cnt.sum()]:
        cnt[i] += 1
    out = [c for c, k in zip(names, cnt) for _ in range(k)]
    return [out[i] for i in rng.permutation(len(out))]


def plan_split(city: SyntheticCity, split: str) -> dict[str, Any]:
    """Database places/cutouts and query poses of one split (no rendering)."""
    cfg = city.cfg
    seed = int(cfg["seed"])
    rng = _split_rng(seed, split, 1)
    xy, head = city.street_points(float(cfg["db_spacing"]), split)
    if cfg["db_lateral"] > 0:
        lat = rng.uniform(-cfg["db_lateral"], cfg["db_lateral"], len(xy))
        xy = xy + lat[:, None] * np.stack([np.sin(head), -np.cos(head)], 1)
    n_yaw = int(cfg["db_yaws"])
    jit = np.deg2rad(cfg["db_yaw_jitter_deg"])
    yaw0 = head + rng.uniform(-jit, jit, len(xy))
    db = []
    for i, (p, y0) in enumerate(zip(xy, yaw0)):
        for k in range(n_yaw):
            yaw = float((y0 + 2 * np.pi * k / n_yaw) % (2 * np.pi))
            db.append({"name": f"database/{split}/{i // 1000:03d}/{i:06d}_yaw{k:02d}.jpg", "place": i,
                       "x": float(p[0]), "y": float(p[1]), "yaw": yaw, "pitch": 0.0,
                       "eye": float(cfg["eye_height"]), "fov": float(cfg["fov_deg"]),
                       "condition": cfg["db_condition"], "seed": _task_seed(seed, SPLITS.index(split), 1, i, k)})
    queries = _plan_queries(city, split, xy)
    return {"db": db, "db_places": len(xy), "queries": queries}


def _plan_queries(city: SyntheticCity, split: str, db_xy: np.ndarray) -> list[dict[str, Any]]:
    from scipy.spatial import cKDTree

    cfg = city.cfg
    seed = int(cfg["seed"])
    n = int(cfg[f"queries_{split}"])
    if n == 0:
        return []
    if len(db_xy) == 0:
        raise ValueError(f"synthetic city: split {split!r} has no database places (district too small)")
    rng = _split_rng(seed, split, 2)
    tree = cKDTree(db_xy)
    segs = city.street_segments(split)
    lengths = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
    prob = lengths / lengths.sum()
    mix = cfg.get("train_condition_mix") if split == "train" else None
    conds = _condition_list(mix or cfg["condition_mix"], n, rng)
    lo, hi, lat_max = cfg["query_offset_min"], cfg["query_offset_max"], cfg["query_lateral_max"]
    out: list[dict[str, Any]] = []
    attempts = 0
    while len(out) < n:
        attempts += 1
        if attempts > 2000 * n + 10000:
            raise ValueError(f"synthetic city: cannot place {n} {split} queries {lo}-{hi} m from a database place "
                             f"(query_lateral_max={lat_max}, db_spacing={cfg['db_spacing']}); widen the range")
        k = int(rng.choice(len(segs), p=prob))
        x0, y0, x1, y1 = segs[k]
        s = rng.uniform(0, 1)
        d = np.array([x1 - x0, y1 - y0]) / lengths[k]
        lat = rng.uniform(-lat_max, lat_max)
        p = np.array([x0, y0]) + s * lengths[k] * d + lat * np.array([d[1], -d[0]])
        dist, _ = tree.query(p)
        if not (lo <= dist <= hi):
            continue
        j = len(out)
        cond = conds[j]
        yaw = float(rng.uniform(0, 2 * np.pi))
        pitch = float(np.deg2rad(rng.normal(0, cfg["query_pitch_jitter_deg"])))
        eye = float(cfg["eye_height"] + rng.normal(0, cfg["query_height_jitter"]))
        fov = float(cfg["fov_deg"] + rng.uniform(-1, 1) * cfg["query_fov_jitter_deg"])
        eff = sample_effects(rng, cfg, int(cfg["image_width"]))
        n_ped = int(rng.integers(1, int(cfg["occluder_max"]) + 1)) if (
            cfg["occluder_max"] > 0 and rng.random() < cfg["occluder_rate"]) else 0
        out.append({"name": f"{split}/{j // 1000:03d}/{j:06d}_{cond}.jpg", "x": float(p[0]), "y": float(p[1]),
                    "yaw": yaw, "pitch": pitch, "eye": eye, "fov": fov, "condition": cond,
                    "exposure": eff.exposure, "white_balance": list(eff.white_balance), "blur": eff.blur_sigma,
                    "pedestrians": n_ped, "nearest_db_m": float(dist),
                    "seed": _task_seed(seed, SPLITS.index(split), 2, j)})
    return out


#: a scene view's camera stays this far (m) from the val / test districts' streets: the distance
#: within which two views count as one place (Recall@N's 25 m), so no scene view shows a val / test place
SCENE_CLEARANCE_M = 25.0


def _scene_pool(city: SyntheticCity) -> np.ndarray:
    """Facade segments the scene set may show: on a training or buffer block, and every camera
    position :func:`_scene_pose` can draw for it more than :data:`SCENE_CLEARANCE_M` from the
    street extent of the val / test districts (a buffer block's facades on a val / test boundary
    street, or near its corner, are also in the val / test databases' views)."""
    kinds = np.array(city.col_kind, dtype=object)[city.seg_block[:, 0]]
    pool = (kinds == "train") | (kinds == "buffer")
    a, b, nrm = city.seg_a, city.seg_b, city.seg_n
    clear = np.full(len(a), np.inf)
    for s in ("val", "test"):
        (x0, x1), (y0, y1) = city.regions[s].x_range, city.regions[s].y_range
        for frac in (0.3, 0.7):                                     # the extent of _scene_pose's draws
            for d in (4.0, 2 * city.half_street - 2.0):
                p = a + frac * (b - a) + d * nrm
                dx = np.maximum(np.maximum(x0 - p[:, 0], p[:, 0] - x1), 0.0)
                dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y1), 0.0)
                clear = np.minimum(clear, np.hypot(dx, dy))
    return pool & (clear > SCENE_CLEARANCE_M)


def _places_categories(city: SyntheticCity) -> list[tuple[str, str, np.ndarray]]:
    """(category path '/b/brick_row', kind, candidate ids) for the scene set, sorted by name."""
    n_styles = int(city.cfg["n_styles"])
    pool = _scene_pool(city)                            # never a view of the val / test districts
    out = []
    # a style seen only in or near the val / test districts is no scene class (its views would show their places)
    for s in range(n_styles):
        ids = np.flatnonzero((city.seg_style == s) & pool)
        if len(ids):
            name = st.STYLE_NAMES[s]
            out.append((f"/{name[0]}/{name}", "facade", ids))
    hedges = np.flatnonzero((city.seg_style == st.HEDGE_STYLE) & pool)
    if len(hedges):
        out.append(("/p/park_edge", "facade", hedges))
    if city.cfg["lakeside"]:
        out.append(("/l/lakeside", "lake", np.zeros(0, np.int64)))
    if len(out) < 2:
        raise ValueError(f"synthetic city: only {len(out)} scene class(es) stand clear of the val / test districts; "
                         f"add train_cols")
    return sorted(out, key=lambda t: t[0])


def plan_places(city: SyntheticCity) -> dict[str, Any]:
    """Scene-classification views (Places365 layout): facade styles and district types."""
    cfg = city.cfg
    seed = int(cfg["seed"])
    rng = np.random.default_rng(np.random.SeedSequence([seed, 31]))
    cats = _places_categories(city)
    size = int(cfg["places_size"])
    mix = {"day": 0.7, "sunset": 0.15, "night": 0.15}
    train, val = [], []
    for ci, (cat, kind, ids) in enumerate(cats):
        for part, count in (("train", int(cfg["places_train_per_class"])), ("val", int(cfg["places_val_per_class"]))):
            conds = _condition_list(mix, count, rng)
            for j in range(count):
                pose = _scene_pose(city, kind, ids, rng)
                item = {"category": cat, "label": ci, "x": pose.x, "y": pose.y, "yaw": pose.yaw,
                        "pitch": pose.pitch, "eye": float(cfg["eye_height"]), "fov": 70.0,
                        "condition": conds[j], "seed": int(rng.integers(2 ** 31)), "size": size}
                (train if part == "train" else val).append(item)
    per_cat: dict[str, int] = {}
    for it in train:
        per_cat[it["category"]] = per_cat.get(it["category"], 0) + 1
        it["list_name"] = f"{it['category']}/{per_cat[it['category']]:08d}.jpg"
        it["name"] = f"places365/data_256{it['list_name']}"
    for j, it in enumerate(val):
        it["list_name"] = f"Places365_val_{j + 1:08d}.jpg"
        it["name"] = f"places365/val_256/{it['list_name']}"
    return {"categories": [c[0] for c in cats], "train": train, "val": val}


def _lakeside_x(city: SyntheticCity, u: float) -> float:
    """x of a lakeside scene view for a uniform draw ``u``: uniform over the lakeside street
    ``[xs[1], xs[-2]]`` less the val / test districts and :data:`SCENE_CLEARANCE_M` around them."""
    lo, hi = float(city.xs[1]), float(city.xs[-2])
    cuts = sorted((city.regions[s].x_range[0] - SCENE_CLEARANCE_M, city.regions[s].x_range[1] + SCENE_CLEARANCE_M)
                  for s in ("val", "test"))
    parts, x = [], lo
    for c0, c1 in cuts:
        if c0 > x:
            parts.append((x, min(c0, hi)))
        x = max(x, c1)
    if x < hi:
        parts.append((x, hi))
    parts = [(a, b) for a, b in parts if b > a]
    if not parts:
        raise ValueError("synthetic city: no lakeside street clear of the val / test districts for the scene set")
    widths = np.array([b - a for a, b in parts])
    ends = np.cumsum(widths)
    t = u * widths.sum()
    k = min(int(np.searchsorted(ends, t, side="right")), len(parts) - 1)
    return parts[k][0] + (t - (ends[k] - widths[k]))


def _scene_pose(city: SyntheticCity, kind: str, ids: np.ndarray, rng: np.random.Generator) -> Pose:
    if kind == "lake":
        x = float(_lakeside_x(city, rng.uniform(0, 1)))
        y = float(city.ys[0] + rng.uniform(-city.road_half, city.road_half))
        return Pose(x, y, float(-np.pi / 2 + rng.uniform(-0.6, 0.6)), float(np.deg2rad(rng.uniform(-3, 5))))
    k = int(rng.choice(ids))
    a, b, nrm = city.seg_a[k], city.seg_b[k], city.seg_n[k]
    s = rng.uniform(0.3, 0.7)
    d = rng.uniform(4.0, 2 * city.half_street - 2.0)
    p = a + s * (b - a) + d * nrm
    yaw = float(np.arctan2(-nrm[1], -nrm[0]) + rng.uniform(-0.45, 0.45))
    return Pose(float(p[0]), float(p[1]), yaw, float(np.deg2rad(rng.uniform(0, 12))))


# ---------------------------------------------------------------------------------- rendering
def _render_task(task: tuple) -> None:
    import cv2

    city = _WORKER_CITY
    assert city is not None
    path, pose, cond, w, h, fov, eye, eff, ped, seed, quality = task
    peds = None
    if ped:
        prng = np.random.default_rng(np.random.SeedSequence([seed, 5]))
        peds = sample_pedestrians(prng, pose.x, pose.y, pose.yaw, fov, ped)
    img = city.render(pose, cond, width=w, height=h, fov_deg=fov, eye_height=eye, effects=eff,
                      extra_sprites=peds, seed=seed)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.ascontiguousarray(img[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality]):
        raise OSError(f"{path}: could not write JPEG")


def _init_worker(cfg: dict) -> None:  # pragma: no cover - only used with the spawn start method
    global _WORKER_CITY
    if _WORKER_CITY is None or _WORKER_CITY.cfg != cfg:
        _WORKER_CITY = SyntheticCity(cfg)


def _run_tasks(city: SyntheticCity, tasks: list[tuple], workers: int, progress: bool) -> None:
    global _WORKER_CITY
    from tqdm import tqdm

    _WORKER_CITY = city
    city.renderer()  # build lookup tables once, before forking (shared copy-on-write)
    bar = tqdm(total=len(tasks), desc="synthetic city: rendering", unit="img", disable=not progress,
               mininterval=1.0)
    try:
        if workers <= 1 or len(tasks) < 64:
            for t in tasks:
                _render_task(t)
                bar.update(1)
            return
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        with ctx.Pool(workers, initializer=_init_worker, initargs=(city.cfg,)) as pool:
            for _ in pool.imap_unordered(_render_task, tasks, chunksize=16):
                bar.update(1)
    finally:
        bar.close()


def _deterministic_mat_header(path: Path) -> None:
    """scipy writes the creation time into the 116-byte MAT header; make it constant."""
    data = bytearray(path.read_bytes())
    data[:116] = _MAT_HEADER.ljust(116, b" ")[:116]
    atomic_write_bytes(path, bytes(data))


def generate(cfg: Mapping[str, Any], out_dir: str | Path, workers: int = 2, progress: bool = True,
             city: SyntheticCity | None = None) -> dict[str, Any]:
    """Write the whole dataset for ``cfg`` into ``out_dir`` (should be new/empty). Returns the manifest."""
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    city = city or SyntheticCity(cfg)
    cfg = city.cfg
    W, H, q = int(cfg["image_width"]), int(cfg["image_height"]), int(cfg["jpeg_quality"])
    tasks: list[tuple] = []
    plans = {}
    for split in SPLITS:
        plan = plan_split(city, split)
        plans[split] = plan
        for d in plan["db"]:
            tasks.append((out / d["name"], Pose(d["x"], d["y"], d["yaw"], 0.0), d["condition"], W, H, d["fov"],
                          d["eye"], None, 0, d["seed"], q))
        for r in plan["queries"]:
            eff = Effects(exposure=r["exposure"], white_balance=tuple(r["white_balance"]), blur_sigma=r["blur"])
            tasks.append((out / QUERIES_DIR / r["name"], Pose(r["x"], r["y"], r["yaw"], r["pitch"]), r["condition"],
                          W, H, r["fov"], r["eye"], eff, r["pedestrians"], r["seed"], q))
    places = plan_places(city)
    for it in places["train"] + places["val"]:
        s = it["size"]
        tasks.append((out / it["name"], Pose(it["x"], it["y"], it["yaw"], it["pitch"]), it["condition"], s, s,
                      it["fov"], it["eye"], None, 0, it["seed"], q))
    _run_tasks(city, tasks, workers, progress)

    splits_summary = {}
    for split in SPLITS:
        plan = plans[split]
        db, qs = plan["db"], plan["queries"]
        utm_db = SyntheticCity.to_utm(np.array([[d["x"], d["y"]] for d in db]).reshape(-1, 2))
        utm_q = SyntheticCity.to_utm(np.array([[r["x"], r["y"]] for r in qs]).reshape(-1, 2))
        mat = out / "datasets" / f"synthetic_{split}.mat"
        save_dbstruct(DbStruct(which_set=split, db_image_fns=[d["name"] for d in db], utm_db=utm_db,
                               q_image_fns=[r["name"] for r in qs], utm_q=utm_q, pos_dist_thr=25.0,
                               pos_dist_sq_thr=625.0, non_triv_pos_dist_sq_thr=100.0), mat)
        _deterministic_mat_header(mat)
        atomic_write_json(out / "meta" / f"{split}.json", {"split": split, "db": db, "queries": qs})
        conds = {c: sum(r["condition"] == c for r in qs) for c in CONDITIONS}
        splits_summary[split] = {"db_places": plan["db_places"], "db_images": len(db), "queries": len(qs),
                                 "query_conditions": conds, "mat": f"datasets/synthetic_{split}.mat"}
    _write_places(out, places)
    manifest = {
        "generator": "src.data.synthetic",
        "generator_version": GENERATOR_VERSION,
        "hash": config_hash(cfg),
        "config": dict(cfg),
        "conventions": {
            "local_frame": "x = east, y = north, metres; yaw radians CCW from east; pitch radians, + = up",
            "utm": "utm = local + utm_offset (easting, northing); utmDb/utmQ in the .mat are 2 x N",
            "utm_offset": list(UTM_OFFSET),
            "db_names": "relative to root", "query_names": f"relative to root/{QUERIES_DIR}",
            "query_condition_regex": CONDITION_PATTERN,
        },
        "splits": splits_summary,
        "places365": {"root": "places365", "classes": places["categories"], "train_images": len(places["train"]),
                      "val_images": len(places["val"]), "image_size": int(cfg["places_size"])},
        "generation_seconds": round(time.perf_counter() - t0, 2),
    }
    atomic_write_json(out / MANIFEST, manifest)
    return manifest


def _write_places(out: Path, places: dict[str, Any]) -> None:
    root = out / "places365"
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_text(root / "categories_places365.txt",
                      "".join(f"{c} {i}\n" for i, c in enumerate(places["categories"])))
    atomic_write_text(root / "places365_train_standard.txt",
                      "".join(f"{it['list_name']} {it['label']}\n" for it in places["train"]))
    atomic_write_text(root / "places365_val.txt",
                      "".join(f"{it['list_name']} {it['label']}\n" for it in places["val"]))
    (root / "data_256").mkdir(exist_ok=True)
    (root / "val_256").mkdir(exist_ok=True)
    link = root / "data_256_standard"   # torchvision's name for the extracted train folder
    if not link.exists():
        try:
            os.symlink("data_256", link, target_is_directory=True)
        except OSError:  # pragma: no cover - filesystems without symlinks
            shutil.copytree(root / "data_256", link)


# ---------------------------------------------------------------------------------- cache
def read_manifest(root: str | Path) -> dict[str, Any] | None:
    """The manifest of a generated dataset, or ``None`` if absent/unreadable."""
    p = Path(root) / MANIFEST
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


#: The top-level entries of a generated city (the ``.tmp-*`` files of an interrupted atomic write aside).
CITY_ENTRIES = frozenset({MANIFEST, "datasets", "database", QUERIES_DIR, "meta", "places365"})


def _is_city_manifest(m: Any) -> bool:
    """``m`` (a parsed manifest.json) is one this generator wrote: a mapping with its ``hash`` and ``config``."""
    return isinstance(m, Mapping) and isinstance(m.get("hash"), str) and isinstance(m.get("config"), Mapping)


def _foreign_entries(root: Path) -> list[str]:
    """Top-level names in ``root`` that no generated city holds (sorted)."""
    return sorted(p.name for p in root.iterdir() if p.name not in CITY_ENTRIES and not p.name.startswith(TMP_PREFIX))


def _complete(root: Path, manifest: Mapping[str, Any]) -> bool:
    need = [root / "datasets" / f"synthetic_{s}.mat" for s in SPLITS]
    need.append(root / "places365" / "categories_places365.txt")
    return all(p.is_file() for p in need)


@contextlib.contextmanager
def _lock(root: Path, blocking: bool = True) -> Iterator[bool]:
    """Hold ``.<root>.lock`` (beside ``root``); yields False if ``blocking=False`` and another process holds it."""
    import fcntl

    root.parent.mkdir(parents=True, exist_ok=True)
    lock_path = root.parent / f".{root.name}.lock"
    with open(lock_path, "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _leftovers(*roots: Path) -> list[Path]:
    """``.<root>.tmp-<pid>-<hex>`` / ``.<root>.old-<pid>-<hex>`` folders of a (possibly killed) regeneration
    (of each of ``roots``: the folder, and the link to it that older versions named them after)."""
    found: set[Path] = set()
    for root in dict.fromkeys(roots):
        name = glob.escape(root.name)
        found |= {p for kind in ("tmp", "old") for p in root.parent.glob(f".{name}.{kind}-*")}
    return sorted(found)


def _remove_tree(p: Path) -> None:
    """Remove a leftover: a folder tree, or a link (never its target; older versions renamed a linked root
    aside as ``.<link>.old-*``, which ``shutil.rmtree`` refuses, silently with ``ignore_errors``)."""
    if p.is_symlink() or not p.is_dir():
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
    else:
        shutil.rmtree(p, ignore_errors=True)


def _leftover_pid_alive(p: Path) -> bool:
    """Whether the process that wrote the leftover ``p`` (the pid in its name) is still running.

    A name without a pid (``.old-<hex>``, written by older versions under the lock) counts as not running."""
    parts = p.name.rsplit(".", 1)[-1].split("-")
    if len(parts) != 3 or not parts[1].isdigit():
        return False
    try:
        os.kill(int(parts[1]), 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. PermissionError: another user's live process
        return True
    return True


def _remove_dead_leftovers(root: Path, locked: bool, named: Path | None = None) -> None:
    """Remove the leftovers of killed regenerations on the reuse path (``locked``: the caller holds the lock;
    else only if the lock is free right now, never waiting). A live process's folder is never removed.
    ``root`` is the real folder (:func:`_real_root`); ``named``: the path it was given as (a link to it), whose
    leftovers older versions left."""
    roots = (root,) if named is None else (root, named)
    if not any(not _leftover_pid_alive(p) for p in _leftovers(*roots)):
        return
    try:
        with (contextlib.nullcontext(True) if locked else _lock(root, blocking=False)) as free:
            if free:
                for stale in _leftovers(*roots):   # again, under the lock
                    if not _leftover_pid_alive(stale):
                        _remove_tree(stale)
    except OSError:  # a read-only parent folder (no lock file possible): leave them
        pass


def _real_root(root: Path) -> Path:
    """The folder a city at ``root`` is written to: absolute, with every link resolved, so that a root that is
    a symlink has its target regenerated (the link stays) and ``root=.`` is the working folder itself (its lock
    and temporary folders go beside it, as for any root, never inside it). A link loop is a DataError."""
    real = Path(os.path.realpath(root))
    if real.is_symlink():   # realpath stops (non-strict) at a link it cannot resolve: a loop
        raise DataError(root, "symlink loop")
    return real


def _is_cwd(path: Path) -> bool:
    """``path`` is the process's working folder (the same folder, by any name)."""
    try:
        return os.path.samefile(os.getcwd(), path)
    except OSError:
        return False


def prepare(root: str | Path, preset: str = "small", seed: int = 0, overrides: Mapping[str, Any] | None = None,
            *, workers: int = 2, progress: bool = True, force: bool = False, other_settings_hint: str | None = None,
            **kw: Any) -> Path:
    """Generate (or reuse) the synthetic datasets under ``root``; returns ``root``.

    The full config (``preset`` + ``overrides`` + ``kw`` + ``seed``) is hashed; when
    ``root/manifest.json`` holds the same hash the call is a fast no-op. A complete city there
    that was generated with *other settings* is never replaced silently: asked for no particular
    settings (no ``overrides`` / ``kw``: "the city at root", e.g. ``src.evaluate data.root=<the
    demo's city>``) it is used as it is, with one line saying so; asked for other settings, it
    is a :class:`DataError` naming the knobs that differ (``force=True`` replaces it), ending in
    ``other_settings_hint`` (default: the training configs' ``data.root`` / ``+data.prepare.force=true``). The
    configs' default roots (``${city_dir:...}``, :mod:`src.data.synthetic.naming`) name the folder
    after the preset, seed and overrides, so cities with different settings live side by side.
    Otherwise (no city yet, an older generator version with the same settings, ``force``) the
    data are generated into a temporary sibling folder which then replaces ``root`` (a non-empty
    folder without this generator's manifest, or holding anything a city does not, is refused); the
    ``.<root>.tmp-*`` / ``.<root>.old-*`` folders a killed run left are removed under the lock, on the
    reuse path too (only if the lock is free and the process named in the folder is gone). ``workers``
    processes render in parallel (output does not depend on it). A ``root`` that cannot be created is a
    :class:`DataError` before any work. A leading ``~`` of ``root`` is the home folder, as the loaders read it
    (:func:`src.data.sources.load_pitts`). A ``root`` that is a symlink (or lies under one) is resolved first:
    the link's target is what is generated or replaced, the link itself is kept. Returns ``root`` as given
    (``~`` expanded).
    """
    from src.utils.validate import check_writable_dir

    root = Path(os.path.expanduser(str(root)))
    cfg = make_config(preset, seed, {**dict(overrides or {}), **kw})
    h = config_hash(cfg)

    def reusable(m: Mapping[str, Any] | None) -> bool:   # checked before and again under the lock
        return (not force and _is_city_manifest(m) and _complete(root, m)
                and (m.get("hash") == h or _keep_other(root, m, cfg, overrides or kw, other_settings_hint)))

    if reusable(read_manifest(root)):
        _remove_dead_leftovers(_real_root(root), locked=False, named=Path(os.path.abspath(root)))
        return root
    named = Path(os.path.abspath(root))   # the path as given (a link's own name), for older leftovers
    real = _real_root(root)
    check_writable_dir(root, "root")
    if real.exists() and not os.access(real.parent, os.W_OK | os.X_OK):
        raise DataError(root, f"root: folder {real.parent} is not writable (the city is generated beside "
                              f"{real.name} and renamed onto it)")
    if real.is_dir() and os.path.ismount(real):
        raise DataError(root, "root is a mount point (the city is generated beside it and renamed onto it); "
                              "use a folder inside it")
    with _lock(real):
        m = read_manifest(real)  # again: another process may have written it meanwhile
        if reusable(m):
            _remove_dead_leftovers(real, locked=True, named=named)
            return root
        if real.exists() and not real.is_dir():
            raise DataError(root, "exists and is not a folder; cannot write the synthetic city there")
        if real.is_dir() and any(real.iterdir()):
            if not _is_city_manifest(m):
                raise DataError(root, "folder is not empty and holds no synthetic-city manifest.json; "
                                      "refusing to overwrite it (choose another root)")
            foreign = _foreign_entries(real)
            if foreign:
                raise DataError(root, f"folder is not empty and holds {foreign[0]!r}, which is no part of a "
                                      f"synthetic city; refusing to overwrite it (choose another root)")
        for stale in _leftovers(real):
            _remove_tree(stale)   # left by a killed run (we hold the lock)
        for stale in _leftovers(named):   # older versions' names after a link (another lock): only dead ones
            if not _leftover_pid_alive(stale):
                _remove_tree(stale)
        tmp = real.parent / f".{real.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            generate(cfg, tmp, workers=workers, progress=progress)
            old = None
            in_root = _is_cwd(real)   # root=. (or the working folder by any name)
            if real.exists():
                old = real.parent / f".{real.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}"
                os.rename(real, old)
            os.rename(tmp, real)
            if in_root:
                os.chdir(real)   # the working folder was renamed aside: relative paths mean the new city
            if old is not None:
                _remove_tree(old)
        except BaseException:
            _remove_tree(tmp)
            raise
    return root


def _settings_diff(have: Mapping[str, Any], want: Mapping[str, Any]) -> list[str]:
    """Output-relevant knobs (not :data:`RUNTIME_KEYS`) whose values differ between two configs, sorted."""
    keys = (set(have) | set(want)) - set(RUNTIME_KEYS)
    return sorted(k for k in keys if have.get(k) != want.get(k))


def _keep_other(root: Path, m: Mapping[str, Any], cfg: Mapping[str, Any], asked: Any, hint: str | None = None) -> bool:
    """A complete city at ``root`` whose manifest hash differs from ``cfg``'s.

    ``False`` (regenerate it) when it has the same settings (an older generator) or when ``root`` is
    the folder the configs name after these settings (``<preset>_seed<seed>[_<hash>]``: the preset
    itself changed); ``True`` (use it as it is, one line on stderr) when the caller asked for no
    particular settings; else a DataError naming the differing knobs, ending in ``hint`` (what to do instead)."""
    from src.data.synthetic.naming import city_dir

    have = dict(m.get("config") or {})
    diff = _settings_diff(have, cfg)
    name = Path(os.path.abspath(root)).name   # root=. : the working folder's name
    if not diff or name.endswith(Path(city_dir(".", cfg.get("preset"), cfg.get("seed"), asked)).name):
        return False
    knobs = ", ".join(diff[:6]) + (", ..." if len(diff) > 6 else "")
    if not asked:
        print(f"[data] {root}: using the synthetic city there as it was generated (preset {have.get('preset', '?')}, "
              f"seed {have.get('seed', '?')}; {len(diff)} knob(s) differ from the composed config: {knobs})",
              file=sys.stderr)
        return True
    if hint is None:
        hint = ("choose another data.root (the default one is named after the overrides) "
                "or pass +data.prepare.force=true to replace it")
    raise DataError(root / MANIFEST, f"holds a synthetic city generated with other settings (differing: {knobs}); "
                                     f"{hint}")


def load_city(root: str | Path) -> SyntheticCity:
    """Rebuild the city of a generated dataset from its manifest (e.g. to render routes)."""
    m = read_manifest(root)
    if m is None or "config" not in m:
        raise DataError(Path(root) / MANIFEST, "missing or unreadable synthetic-city manifest")
    return SyntheticCity(m["config"])
