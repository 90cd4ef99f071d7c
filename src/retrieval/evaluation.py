"""Descriptor extraction and place-recognition evaluation (Recall@N), one code path for all callers.

* :func:`extract_descriptors` — batched, no-grad, tqdm progress; unreadable images either raise
  or (``on_error="skip"``) leave a NaN row. The one extraction path of evaluation and of the
  training mining cache (validation extracts inside Lightning's loop, sharded under DDP).
* :func:`evaluate_descriptors` — search + (Tokyo) panorama NMS + Recall@N overall and per
  condition, from precomputed descriptors (training validation uses the same function).
* :func:`evaluate_source` — extract database/query descriptors of a :class:`PlaceSource` with a
  model (optionally PCA-whitened), then :func:`evaluate_descriptors`.
* :func:`recall_table_markdown`, :func:`save_results_json` — reports.

Skipped images (``on_error="skip"``): a skipped database image is removed from the search; a
skipped query is excluded from Recall@N and counted in ``result["skipped"]``; ``num_queries`` and
``num_queries_with_positives`` count the evaluated queries (against the evaluated database) only.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from src.data.images import ImageListDataset, collate_skip_none, make_transform
from src.retrieval import tokyo as _tokyo
from src.data.ground_truth import correct_by_distance
from src.retrieval.recall import DEFAULT_NS, recall_by_group, recall_from_correct
from src.retrieval.search import build_index, exact_topk
from src.utils.io import atomic_write_json

ARRAY_KEYS = ("predictions", "distances", "correct")


# ------------------------------------------------------------------------------ extraction
class AllSkipped(RuntimeError):
    """No image of a batch could be read (``on_error="skip"``): nothing to stack a descriptor width from."""


def _forward(model: Callable, images: torch.Tensor | list[torch.Tensor], device: torch.device,
             channels_last: bool = False) -> torch.Tensor:
    if isinstance(images, list):  # differently sized images (no resize): one at a time
        return torch.cat([_forward(model, im.unsqueeze(0), device, channels_last) for im in images])
    images = images.to(device, non_blocking=True)
    if channels_last:
        images = images.contiguous(memory_format=torch.channels_last)
    return model(images).float()


def extract_descriptors(model: Callable, paths_or_dataset: Sequence[str] | Dataset,
                        transform: Callable | None = None, batch_size: int = 32,
                        device: str | torch.device = "cpu", num_workers: int = 0, on_error: str = "raise",
                        progress: bool = True, desc: str = "descriptors", return_valid: bool = False,
                        channels_last: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Global descriptors of a list of images.

    Parameters
    ----------
    model : callable ``(B, 3, H, W) -> (B, D)`` (an ``nn.Module`` is put in eval mode and restored).
    paths_or_dataset : image paths, or a Dataset yielding ``(image tensor, index)`` (or ``None``).
    transform : per-image transform for paths (default :func:`make_transform`).
    on_error : ``"raise"`` or ``"skip"`` (skipped rows are NaN).
    return_valid : also return the (n,) bool mask of images that produced a descriptor.
    channels_last : feed the images in channels_last memory format (a model whose weights are).

    Returns
    -------
    (n, D) float32 array (and the validity mask).
    """
    ds = paths_or_dataset if isinstance(paths_or_dataset, Dataset) else \
        ImageListDataset(list(paths_or_dataset), transform or make_transform(), on_error=on_error)
    n = len(ds)
    device = torch.device(device)
    loader = DataLoader(ds, batch_size=batch_size, shuffle=False, num_workers=num_workers,
                        collate_fn=collate_skip_none, pin_memory=device.type == "cuda")
    is_module = isinstance(model, torch.nn.Module)
    was_training = model.training if is_module else False
    if is_module:
        model.eval()
    out: np.ndarray | None = None
    valid = np.zeros(n, dtype=bool)
    try:
        from tqdm.auto import tqdm

        with torch.inference_mode():
            for batch in tqdm(loader, desc=desc, total=len(loader), disable=not progress, leave=False):
                if batch is None:
                    continue
                images, index = batch
                d = _forward(model, images, device, channels_last).cpu().numpy().astype(np.float32, copy=False)
                if out is None:
                    out = np.full((n, d.shape[1]), np.nan, dtype=np.float32)
                idx = np.asarray(index, dtype=np.int64)
                out[idx] = d
                valid[idx] = True
    finally:
        if is_module and was_training:
            model.train()
    if out is None:
        if n == 0:
            out = np.zeros((0, 0), np.float32)
        else:
            raise AllSkipped(f"none of the {n} images could be read (all skipped)")
    return (out, valid) if return_valid else out


# ------------------------------------------------------------------------------ evaluation
def _apply_pca(pca: Any, x: np.ndarray) -> np.ndarray:
    if pca is None:
        return x
    if isinstance(pca, torch.nn.Module):
        with torch.inference_mode():
            return pca(torch.from_numpy(np.ascontiguousarray(x))).float().cpu().numpy()
    if hasattr(pca, "transform"):
        return np.asarray(pca.transform(x), dtype=np.float32)
    return np.asarray(pca(x), dtype=np.float32)


def fit_pca_whitening(desc: np.ndarray, dim: int | None = None, eps: float = 1e-6) -> torch.nn.Module:
    """PCA-whitening (:class:`src.models.pca.PCAWhitening`) fitted on (n, D) descriptors.

    ``dim`` defaults to ``min(n - 1, D)`` and is clipped to that (a PCA of n descriptors has at
    most n - 1 informative directions). The returned layer maps ``(., D) -> L2-normalised (., dim)``.
    """
    from src.models.pca import PCAWhitening

    x = np.asarray(desc, dtype=np.float32)
    x = x[np.isfinite(x).all(1)]
    dim = int(min(dim or x.shape[1], x.shape[1], max(1, len(x) - 1)))
    return PCAWhitening(x.shape[1], dim, eps=eps).fit(x).eval()


def count_with_positives(source: Any, q_idx: np.ndarray | None = None, db_idx: np.ndarray | None = None) -> int:
    """Number of queries with a database image within ``source.pos_dist_thr``.

    ``q_idx`` / ``db_idx`` restrict the count to those queries / database images (e.g. the ones
    evaluated when unreadable images were skipped); default all.
    """
    from scipy.spatial import cKDTree

    utm_db = np.asarray(source.utm_db, dtype=np.float64)
    utm_q = np.asarray(source.utm_q, dtype=np.float64)
    if db_idx is not None:
        utm_db = utm_db[np.asarray(db_idx, dtype=np.int64)]
    if q_idx is not None:
        utm_q = utm_q[np.asarray(q_idx, dtype=np.int64)]
    if len(utm_db) == 0 or len(utm_q) == 0:
        return 0
    for what, a in (("utm_db", utm_db), ("utm_q", utm_q)):
        if not np.isfinite(a).all():  # PlaceSource rejects these; a duck-typed source may not
            raise ValueError(f"{getattr(source, 'name', 'source')}: {what} holds non-finite (NaN/inf) positions")
    n = cKDTree(utm_db).query_ball_point(utm_q, r=float(source.pos_dist_thr), return_length=True)
    return int((np.asarray(n) > 0).sum())


def evaluate_descriptors(q_desc: np.ndarray, db_desc: np.ndarray, source: Any, ns: Sequence[int] = DEFAULT_NS,
                         use_nms: bool = True, backend: str = "auto", q_valid: np.ndarray | None = None,
                         db_valid: np.ndarray | None = None, k_keep: int | None = None,
                         return_distances: bool = False, search_device: str | torch.device | None = None
                         ) -> dict[str, Any]:
    """Recall@N of precomputed descriptors on ``source`` (a PlaceSource).

    Parameters
    ----------
    q_desc, db_desc : (M, D) / (N, D) float32 descriptors in the source's order.
    source : provides ``utm_db``, ``utm_q``, ``pos_dist_thr``, optional ``q_conditions`` and
        ``db_panorama``.
    use_nms : with ``source.db_panorama``, retrieve ``max(ns)`` times the largest panorama (at least
        ``12 * max(ns)``, :func:`src.retrieval.tokyo.search_depth`) and keep the best cutout per
        panorama (Tokyo 24/7 protocol).
    q_valid, db_valid : masks of descriptors that exist (default: finite rows).
    k_keep : length of the stored prediction lists (default ``max(ns)``).
    return_distances : also return the (M, K) float32 squared descriptor distances.
    backend : exact search backend (``"auto"``/``"torch"``/``"numpy"``/``"faiss"``, see
        :func:`~src.retrieval.search.exact_topk`) or an approximate faiss index ``"ivf"``/``"hnsw"``
        (:func:`~src.retrieval.search.build_index`) for databases too large for exact search.
    search_device : torch device for exact search (e.g. ``"cuda"``); default CPU.

    Returns
    -------
    dict with ``recall`` {"R@N": %}, ``recall_by_condition`` {cond: {...}} or None, ``num_queries``,
    ``num_db``, ``num_queries_with_positives`` (of the ``num_queries`` evaluated queries, against the
    ``num_db`` evaluated database images), ``skipped`` {"db", "queries"}, ``timing``
    {"search_s"}, ``predictions`` (M, K) int64 (``-1`` = none), ``correct`` (M, K) bool and, with
    ``return_distances``, ``distances`` (M, K) float32 (``inf`` = none). The arrays are not
    JSON material: write results with :func:`save_results_json`, which leaves them out.
    """
    ns = tuple(int(n) for n in ns)
    q_desc = np.asarray(q_desc, dtype=np.float32)
    db_desc = np.asarray(db_desc, dtype=np.float32)
    m, n_db = len(q_desc), len(db_desc)
    if m != source.num_queries or n_db != source.num_db:
        raise ValueError(f"{source.name}: descriptors are {m} queries x {n_db} db, source has "
                         f"{source.num_queries} x {source.num_db}")
    q_valid = np.isfinite(q_desc).all(1) if q_valid is None else np.asarray(q_valid, bool)
    db_valid = np.isfinite(db_desc).all(1) if db_valid is None else np.asarray(db_valid, bool)
    k = max(k_keep or 0, max(ns))
    pano = source.db_panorama if use_nms else None
    db_ids = np.flatnonzero(db_valid)
    depth = min(_tokyo.search_depth(k, pano), len(db_ids))
    t0 = time.perf_counter()
    pred = np.full((m, k), -1, dtype=np.int64)
    dist = np.full((m, k), np.inf, dtype=np.float32)
    qi = np.flatnonzero(q_valid)
    if len(qi) and depth > 0:
        if backend in ("ivf", "hnsw"):
            d, i = build_index(db_desc[db_ids], kind=backend).search(q_desc[qi], depth)
            d = np.where(i >= 0, d, np.inf).astype(np.float32)
            i = np.where(i >= 0, i, 0)  # mapped below; masked again after mapping
            miss = d == np.inf
        else:
            d, i = exact_topk(q_desc[qi], db_desc[db_ids], depth, backend=backend, device=search_device)
            miss = None
        i = db_ids[i]
        if miss is not None:
            i[miss] = -1
        if pano is not None:
            i, d = _tokyo.panorama_nms(i, pano, k, dist=d)
        kk = min(k, i.shape[1])
        pred[qi, :kk], dist[qi, :kk] = i[:, :kk], d[:, :kk]
    search_s = time.perf_counter() - t0
    correct = correct_by_distance(pred, source.utm_db, source.utm_q, source.pos_dist_thr)
    recall = recall_from_correct(correct[qi], ns)
    by_cond = None
    if source.q_conditions is not None:
        by_cond = recall_by_group(correct[qi], [source.q_conditions[j] for j in qi], ns)
    out = {
        "name": source.name,
        "recall": recall,
        "recall_by_condition": by_cond,
        "num_queries": int(len(qi)),
        "num_db": int(len(db_ids)),
        "num_queries_with_positives": count_with_positives(source, qi, db_ids),  # of the evaluated ones
        "skipped": {"db": int(n_db - len(db_ids)), "queries": int(m - len(qi))},
        "nms": pano is not None,
        "timing": {"search_s": search_s},
        "predictions": pred,
        "correct": correct,
    }
    if return_distances:
        out["distances"] = dist
    return out


def evaluate_source(model: Callable, source: Any, image_size: Sequence[int] | None = None, batch_size: int = 32,
                    ns: Sequence[int] = DEFAULT_NS, pca_fit_source: Any | None = None, pca: Any | None = None,
                    pca_dim: int | None = None, pca_max_images: int = 10_000,
                    query_resize: int | Sequence[int] | str | None = None, on_error: str = "raise",
                    device: str | torch.device = "cpu", num_workers: int = 0, backend: str = "auto",
                    use_nms: bool = True, progress: bool = True) -> dict[str, Any]:
    """Evaluate ``model`` on ``source``: extract descriptors, search, Recall@N.

    Parameters
    ----------
    model : ``(B, 3, H, W) -> (B, D)`` descriptor model (ImageNet-normalised input).
    source : PlaceSource.
    image_size : ``(H, W)`` database images are resized to (None = native).
    pca : optional PCA applied to both descriptor sets: an ``nn.Module``, an object with
        ``.transform`` or a callable ``np -> np``.
    pca_fit_source : optional PlaceSource whose database descriptors (at most ``pca_max_images``,
        evenly spaced) fit a PCA-whitening (:func:`fit_pca_whitening`, ``pca_dim`` outputs) when
        ``pca`` is not given — the NetVLAD protocol fits it on the training database.
    query_resize : see :func:`src.retrieval.tokyo.query_transform` (e.g. 640 for Tokyo 24/7).
    on_error : ``"raise"`` or ``"skip"`` for unreadable images.

    Returns
    -------
    the dict of :func:`evaluate_descriptors`, with ``timing`` also holding ``extract_db_s``,
    ``extract_q_s`` (and ``pca_fit_s``).
    """
    db_tf = make_transform(image_size)
    q_tf = _tokyo.query_transform(query_resize, image_size)
    kw = dict(batch_size=batch_size, device=device, num_workers=num_workers, on_error=on_error,
              progress=progress, return_valid=True)
    timing: dict[str, float] = {}
    if pca is None and pca_fit_source is not None:
        t0 = time.perf_counter()
        sel = np.unique(np.linspace(0, pca_fit_source.num_db - 1, min(pca_max_images, pca_fit_source.num_db))
                        .round().astype(int))
        fit_desc, ok = extract_descriptors(model, [pca_fit_source.db_paths[i] for i in sel], db_tf,
                                           desc=f"{pca_fit_source.name} PCA", **kw)
        pca = fit_pca_whitening(fit_desc[ok], pca_dim)
        timing["pca_fit_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    db_desc, db_ok = extract_descriptors(model, source.db_paths, db_tf, desc=f"{source.name} database", **kw)
    timing["extract_db_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    q_desc, q_ok = extract_descriptors(model, source.q_paths, q_tf, desc=f"{source.name} queries", **kw)
    timing["extract_q_s"] = time.perf_counter() - t0
    if pca is not None:
        db_desc = _pca_rows(pca, db_desc, db_ok)
        q_desc = _pca_rows(pca, q_desc, q_ok)
    dev = torch.device(device)
    res = evaluate_descriptors(q_desc, db_desc, source, ns=ns, use_nms=use_nms, backend=backend,
                               q_valid=q_ok, db_valid=db_ok, search_device=dev if dev.type == "cuda" else None)
    res["timing"] = {**timing, **res["timing"]}
    res["image_size"] = None if image_size is None else [int(v) for v in image_size]
    res["query_resize"] = (query_resize if query_resize is None or isinstance(query_resize, (int, str))
                           else [int(v) for v in query_resize])
    return res


def _pca_rows(pca: Any, desc: np.ndarray, ok: np.ndarray) -> np.ndarray:
    if not ok.any():
        return desc
    y = _apply_pca(pca, desc[ok])
    out = np.full((len(desc), y.shape[1]), np.nan, dtype=np.float32)
    out[ok] = y
    return out


# ------------------------------------------------------------------------------ reports
def _fmt(v: Any, decimals: int) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return "–"
    return "–" if not np.isfinite(f) else f"{f:.{decimals}f}"


def recall_table_markdown(results: Mapping[str, Mapping[str, Any]], ns: Sequence[int] | None = None,
                          condition_ns: Sequence[int] = (1, 5, 10), title: str | None = None,
                          decimals: int = 1) -> str:
    """Markdown Recall@N table in the layout of the paper's Tables 2/3.

    Rows are models (keys of ``results``, insertion order), columns R@1/5/10/20/25 (or ``ns``).
    When any result has ``recall_by_condition`` (Tokyo 24/7), a second table follows with
    columns ``<condition> R@N`` for ``condition_ns``.
    """
    if not results:
        return ""
    if ns is None:
        first = next(iter(results.values()))["recall"]
        ns = [int(k.split("@")[1]) for k in first]
    lines = []
    if title:
        lines += [f"**{title}**", ""]
    lines.append("| Model | " + " | ".join(f"R@{n}" for n in ns) + " |")
    lines.append("|---|" + "---:|" * len(ns))
    for name, res in results.items():
        rec = res.get("recall", {})
        lines.append(f"| {name} | " + " | ".join(_fmt(rec.get(f"R@{n}"), decimals) for n in ns) + " |")
    conds: list[str] = []
    for res in results.values():
        for c in (res.get("recall_by_condition") or {}):
            if c not in conds:
                conds.append(c)
    if conds:
        order = [c for c in _tokyo.CONDITIONS if c in conds] + [c for c in conds if c not in _tokyo.CONDITIONS]
        cols = [(c, n) for c in order for n in condition_ns]
        lines += ["", "| Model | " + " | ".join(f"{c.capitalize()} R@{n}" for c, n in cols) + " |",
                  "|---|" + "---:|" * len(cols)]
        for name, res in results.items():
            bc = res.get("recall_by_condition") or {}
            lines.append(f"| {name} | " + " | ".join(_fmt(bc.get(c, {}).get(f"R@{n}"), decimals)
                                                    for c, n in cols) + " |")
    return "\n".join(lines) + "\n"


def _jsonable(res: Any, include_arrays: bool) -> Any:
    """``res`` without the per-query arrays (unless ``include_arrays``); :func:`atomic_write_json` does the
    rest (numpy to numbers, NaN / inf to null, paths to strings)."""
    if isinstance(res, Mapping):
        return {str(k): _jsonable(v, include_arrays) for k, v in res.items()
                if include_arrays or k not in ARRAY_KEYS}
    if isinstance(res, (list, tuple)):
        return [_jsonable(v, include_arrays) for v in res]
    return res


def save_results_json(path: str | Path, results: Mapping[str, Any], include_arrays: bool = False) -> None:
    """Write results atomically as JSON; the per-query arrays (predictions, distances, correct)
    are left out unless ``include_arrays``. NaN/inf become ``null``."""
    atomic_write_json(path, _jsonable(results, include_arrays))
