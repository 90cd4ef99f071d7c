"""Tokyo 24/7 retrieval protocol: 12-cutout panorama NMS, search depth and query resizing.

The dataset facts (query conditions, panorama ids) are :mod:`src.data.tokyo`.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from src.data.tokyo import CONDITIONS  # noqa: F401  (the condition order of the per-condition tables)


def panorama_nms(pred_idx: np.ndarray, db_panorama: np.ndarray, k: int,
                 dist: np.ndarray | None = None) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Keep only the best-ranked cutout of each panorama in every ranked list.

    Parameters
    ----------
    pred_idx : (M, K') int ranked database indices (best first); ``-1`` entries are ignored.
        Retrieve more than ``k`` (:func:`search_depth`: ``k`` times the largest panorama, at least
        ``12 * k``) so that the list can be re-filled to ``k``.
    db_panorama : (N,) int panorama id per database image.
    k : length of the returned lists.
    dist : optional (M, K') distances that are filtered alongside.

    Returns
    -------
    (M, k) int64 indices, padded with ``-1`` where fewer than ``k`` distinct panoramas were
    retrieved; with ``dist`` also the (M, k) float32 distances (``inf`` padding).
    """
    pred_idx = np.asarray(pred_idx, dtype=np.int64)
    pano = np.asarray(db_panorama, dtype=np.int64).ravel()
    m = pred_idx.shape[0]
    out = np.full((m, k), -1, dtype=np.int64)
    out_d = np.full((m, k), np.inf, dtype=np.float32) if dist is not None else None
    for i in range(m):
        row = pred_idx[i]
        valid = np.flatnonzero(row >= 0)
        if valid.size == 0:
            continue
        _, first = np.unique(pano[row[valid]], return_index=True)
        keep = valid[np.sort(first)][:k]
        out[i, : keep.size] = row[keep]
        if out_d is not None:
            out_d[i, : keep.size] = np.asarray(dist)[i, keep]
    return (out, out_d) if out_d is not None else out


def search_depth(k: int, db_panorama: np.ndarray | None, cutouts_per_panorama: int = 12) -> int:
    """How many neighbours to retrieve so that NMS can still return ``k`` panoramas.

    ``k`` times the largest panorama (its number of database images), at least ``cutouts_per_panorama``
    (Tokyo 24/7's 12 cutouts): panoramas grouped by identical position (names without the
    ``_PPP_YYY`` tail) may hold more, e.g. 24 (2 pitches x 12 yaws, as Pittsburgh), and a list of
    ``k`` such panoramas needs ``k`` times that many neighbours."""
    if db_panorama is None:
        return k
    pano = np.asarray(db_panorama).ravel()
    largest = int(np.unique(pano, return_counts=True)[1].max()) if pano.size else 0
    return k * max(int(cutouts_per_panorama), largest)


def query_transform(query_resize: int | Sequence[int] | str | None, image_size: Sequence[int] | None):
    """Transform for query images under a ``query_resize`` policy.

    Tokyo 24/7 queries are 3264x2448 iPhone photos while the database cutouts are 640x480.

    * ``None``: same as the database (``make_transform(image_size)``).
    * an int L (e.g. ``640``): resize so that the long side is L, aspect kept (matches the
      640-pixel database cutouts; the usual Tokyo protocol).
    * ``"model"`` / ``"db"``: resize to the model's ``image_size`` (like the database).
    * ``(H, W)``: resize to exactly that size.
    """
    from src.data.images import make_transform

    if query_resize is None or (isinstance(query_resize, str) and query_resize in ("model", "db")):
        return make_transform(image_size)
    if isinstance(query_resize, str):
        raise ValueError(f"query_resize must be None, an int, (H, W), 'model' or 'db'; got {query_resize!r}")
    if isinstance(query_resize, (int, np.integer)):
        return make_transform(None, long_side=int(query_resize))
    h, w = query_resize
    return make_transform((int(h), int(w)))
