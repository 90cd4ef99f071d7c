"""``python -m src.retrieve database=FOLDER queries=FOLDER_OR_FILE ckpt_path=CKPT [k=25]``.

Top-k database images for each query image of a user's own folders. Database positions come from a
CSV beside the images, ``@UTM`` file names or EXIF GPS (:mod:`src.data.folders`); descriptors and
the search index are cached next to the database and reused (:mod:`src.retrieval.index`). Writes
``retrieval.csv``, ``retrieval.json`` and ``grids/`` (see :mod:`src.retrieval.folder_search`);
prints Recall@N when the queries have positions. ``ckpt_path`` is required (one clear line if not);
every other option is checked first too (:func:`validate_retrieve`), one line naming it, and so are the paths
(:func:`check_retrieve_paths`): ``output=`` inside the database or query folder is refused (its grids would be
listed as images on the next run), and so is an index cache folder that cannot be written (a read-only database:
set ``cache_dir=``) unless it already holds caches to reuse.
"""
from __future__ import annotations

import os
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from src.utils.errors import DataError
from src.utils.runtime import cli_errors, require_values


def recall_line(rep: dict) -> str:
    """The Recall@N line of a :func:`~src.retrieval.folder_search.retrieve_folders` report: its base is
    the queries scored (with a position and readable), and the unreadable ones skipped are counted."""
    skipped = rep["num_queries_with_position"] - rep["num_queries_scored"]
    return (f"Recall@N ({rep['num_queries_scored']} queries with a position"
            + (f", {skipped} unreadable skipped" if skipped else "") + f", {rep['pos_thr_m']:g} m): "
            + "  ".join(f"{n} {v:.1f}" for n, v in rep["recall"].items()))


def validate_retrieve(cfg: DictConfig) -> None:
    """The options of ``src.retrieve``, before any work (as ``src.evaluate`` checks its own): one
    :class:`~src.utils.errors.DataError` line naming the key (``pos_thr=-25``, ``recall_ns=[0,1]``,
    ``image_size=[120]``, ``batch_size=0``, ``origin_wgs84=[95,0]``, ``index_params.nprobe=0`` ...)."""
    from src.data.folders import check_origin
    from src.retrieval.index import INDEX_KINDS
    from src.retrieval.search import check_index_params
    from src.utils.validate import (check_bool, check_choice, check_device, check_float, check_int, check_int_list,
                                    check_size)

    check_int(cfg, "k", lo=1)
    check_float(cfg, "pos_thr", lo=0.0, lo_open=True)   # metres; squared inside, so a negative one is no radius
    check_int_list(cfg, "recall_ns", lo=1)
    check_size(cfg, "image_size", allow_none=True)
    check_int(cfg, "batch_size", lo=1)
    check_int(cfg, "num_workers", lo=0)
    check_int(cfg, "grid_k", lo=1)
    check_int(cfg, "max_grids", lo=0)
    check_device(cfg)
    check_choice(cfg, "index", INDEX_KINDS)
    params = cfg.get("index_params")
    check_index_params(OmegaConf.to_container(params, resolve=True) if OmegaConf.is_config(params) else params)
    check_choice(cfg, "on_error", ("raise", "skip"))
    for key in ("rebuild", "grids", "progress"):
        check_bool(cfg, key)
    origin = cfg.get("origin_wgs84")
    check_origin(OmegaConf.to_container(origin) if OmegaConf.is_config(origin) else origin)


def _folder_root(path: object) -> Path | None:
    """The folder that :func:`src.data.folders.load_folder` lists for ``database=`` / ``queries=`` (resolved, as it
    does), or None for one image file or a path that is not there (the listing says so, one line)."""
    p = Path(str(path)).expanduser()
    try:
        return p.resolve() if p.is_dir() else None
    except OSError:   # the listing names the problem
        return None


def _listed_below(out: Path, root: Path) -> bool:
    """``out`` is ``root`` or inside it, in a folder the listing enters (hidden folders are skipped)."""
    try:
        rel = Path(os.path.realpath(out)).relative_to(root)
    except ValueError:
        return False
    return not any(part.startswith(".") for part in rel.parts)


def check_retrieve_paths(cfg: DictConfig, out: Path) -> None:
    """Before any work: ``output`` is not inside the database or query folder (the next run would list its own
    ``grids/*.png`` as images), and the index cache folder can be written unless it already holds caches to
    reuse (a read-only database with a prebuilt cache is searched as it is; otherwise the run would end,
    after extracting every descriptor, on the cache write)."""
    from src.retrieval.index import CACHE_DIRNAME, cache_dir_error, cache_dir_problem

    for key, what in (("database", "database"), ("queries", "query")):
        root = _folder_root(cfg.get(key))
        if root is not None and _listed_below(out, root):
            raise DataError(out, f"output is inside the {key} folder {root}: its grids/*.png would be listed as "
                                 f"{what} images on the next run; set output= to a folder outside it")
    db_root = _folder_root(cfg.get("database"))
    cache = Path(str(cfg.cache_dir)) if cfg.get("cache_dir") else (db_root / CACHE_DIRNAME if db_root else None)
    if cache is None:
        return
    problem = cache_dir_problem(cache)
    if problem is not None:
        try:
            reusable = any(cache.glob("index_*.npz"))
        except OSError:
            reusable = False
        if not reusable:
            raise cache_dir_error(cache, problem)


def retrieve(cfg: DictConfig) -> dict:
    from src.retrieval.folder_search import device_of, load_model, retrieve_folders

    from src.utils.validate import check_output_dir

    require_values(cfg)
    validate_retrieve(cfg)
    out = check_output_dir(cfg)
    check_retrieve_paths(cfg, out)
    device = device_of(str(cfg.device))
    model = load_model(cfg.get("ckpt_path"), device)
    plain = OmegaConf.to_container(cfg, resolve=True)
    rep = retrieve_folders(
        model, str(cfg.database), str(cfg.queries), k=int(cfg.k), output_dir=out,
        image_size=plain.get("image_size"), batch_size=int(cfg.batch_size), device=device,
        num_workers=int(cfg.num_workers), cache_dir=cfg.get("cache_dir"), index=str(cfg.index),
        index_params=plain.get("index_params") or {}, rebuild=bool(cfg.rebuild),
        database_csv=cfg.get("database_csv"), queries_csv=cfg.get("queries_csv"),
        origin_wgs84=plain.get("origin_wgs84"), pos_thr=float(cfg.pos_thr), recall_ns=list(cfg.recall_ns),
        grids=bool(cfg.grids), grid_k=int(cfg.grid_k), max_grids=int(cfg.max_grids), on_error=str(cfg.on_error),
        progress=bool(cfg.progress))
    t = rep["timings_s"]
    ix = rep["index"]
    how = "reused" if ix["reused"] else ("updated" if ix.get("reused_descriptors") else "built") + \
        f" ({ix['extracted']} images extracted)"
    print(f"index {how} in {t['index_s']:.2f} s; {rep['num_queries']} queries in {t['queries_s']:.2f} s, "
          f"search {t['search_s']:.3f} s")
    if rep["recall"] is not None:
        print(recall_line(rep))
    print(f"csv: {rep['csv']}\njson: {rep['json']}" + (f"\ngrids: {rep['grids']}" if "grids" in rep else ""))
    return rep


@hydra.main(version_base="1.3", config_path="../conf", config_name="retrieve")
@cli_errors
def main(cfg: DictConfig) -> None:
    retrieve(cfg)


if __name__ == "__main__":
    main()
