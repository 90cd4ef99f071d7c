"""Geographic ground truth with a KD-tree (never an all-pairs distance matrix).

NetVLAD protocol (Pittsburgh, Tokyo):

* evaluation positives: database images within ``posDistThr`` = 25 m of the query;
* training positives: within ``sqrt(nonTrivPosDistSqThr)`` = 10 m;
* training negatives: farther than 25 m, i.e. the complement of the *potential positives*
  ``positives_within(..., 25)`` (:func:`negatives_mask`; the miner is :mod:`src.data.triplets`).

Distances are Euclidean in the UTM plane; a database image at exactly ``radius`` counts as
positive (``<=``, as ``cKDTree.query_ball_point``).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def as_positions(a, what: str = "positions", finite: bool = True) -> np.ndarray:
    """``a`` as (N, 2) float64 easting/northing: (N, 2), one (2,) point, or empty. Anything else (e.g.
    the (2, N) layout of a dbStruct's utmDb) raises, where a reshape would silently regroup the values.

    With ``finite`` (the default) a NaN/inf coordinate raises ``ValueError`` naming the first row;
    ``finite=False`` lets them through (positions that are unknown on purpose, e.g. folder images
    without coordinates, which the caller masks itself)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.size == 0:
        return arr.reshape(0, 2)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr.reshape(1, 2)
    elif not (arr.ndim == 2 and arr.shape[1] == 2):
        hint = " (a (2, N) array: pass its transpose)" if arr.ndim == 2 and arr.shape[0] == 2 else ""
        raise ValueError(f"{what} must be (N, 2) easting/northing, got shape {arr.shape}{hint}")
    if finite:
        bad = ~np.isfinite(arr).all(1)
        if bad.any():
            raise ValueError(f"{what}: {int(bad.sum())} of {len(arr)} positions are not finite (NaN/inf; first at "
                             f"row {int(np.argmax(bad))}: {arr[np.argmax(bad)].tolist()})")
    return arr


def _xy(a: np.ndarray, what: str = "positions") -> np.ndarray:
    # the search helpers take positions as given (NaN rows: unknown positions the caller masks)
    return np.ascontiguousarray(as_positions(a, what, finite=False))


def positives_within(utm_db: np.ndarray, utm_q: np.ndarray, radius: float, sort: bool = True,
                     return_distances: bool = False, tree: cKDTree | None = None
                     ) -> list[np.ndarray] | tuple[list[np.ndarray], list[np.ndarray]]:
    """Indices of database points within ``radius`` metres of every query.

    Parameters
    ----------
    utm_db : (N, 2) database positions (easting, northing).
    utm_q : (M, 2) query positions.
    radius : metres (inclusive).
    sort : order each list by increasing distance (ties by index); else by index.
    return_distances : also return the matching distance arrays.
    tree : optional prebuilt ``cKDTree(utm_db)`` (reuse across radii).

    Returns
    -------
    list of M int64 arrays (and, with ``return_distances``, M float64 arrays).
    """
    db, q = _xy(utm_db, "utm_db"), _xy(utm_q, "utm_q")
    m = len(q)
    if m == 0:
        return ([], []) if return_distances else []
    if len(db) == 0:
        empty = [np.zeros(0, np.int64) for _ in range(m)]
        return (empty, [np.zeros(0) for _ in range(m)]) if return_distances else empty
    tree = tree if tree is not None else cKDTree(db)
    lists = tree.query_ball_point(q, r=float(radius))
    counts = np.fromiter((len(x) for x in lists), dtype=np.int64, count=m)
    flat = np.fromiter((j for x in lists for j in x), dtype=np.int64, count=int(counts.sum()))
    qid = np.repeat(np.arange(m), counts)
    d = np.sqrt(((db[flat] - q[qid]) ** 2).sum(1)) if (sort or return_distances) else None
    order = np.lexsort((flat, d, qid)) if sort else np.lexsort((flat, qid))
    flat = flat[order]
    splits = np.cumsum(counts)[:-1]
    idx = np.split(flat, splits)
    if not return_distances:
        return idx
    return idx, np.split(d[order], splits)


def negatives_mask(potential_pos: np.ndarray, num_db: int) -> np.ndarray:
    """(N,) bool, True for database images that may serve as negatives of one query."""
    mask = np.ones(num_db, dtype=bool)
    mask[np.asarray(potential_pos, dtype=np.int64)] = False
    return mask


def correct_matrix(pred_idx: np.ndarray, positives: list[np.ndarray]) -> np.ndarray:
    """(M, K) bool: ``pred_idx[i, j]`` is one of ``positives[i]`` (``-1`` never is)."""
    pred = np.asarray(pred_idx, dtype=np.int64)
    if len(positives) != pred.shape[0]:
        raise ValueError(f"{pred.shape[0]} ranked lists but {len(positives)} positive sets")
    out = np.zeros(pred.shape, dtype=bool)
    for i, p in enumerate(positives):
        if len(p):
            out[i] = np.isin(pred[i], p)
    return out & (pred >= 0)


def correct_by_distance(pred_idx: np.ndarray, utm_db: np.ndarray, utm_q: np.ndarray,
                        radius: float) -> np.ndarray:
    """(M, K) bool: retrieved image within ``radius`` of the query (same as :func:`correct_matrix`
    with ``positives_within(..., radius)``, computed only for the retrieved pairs)."""
    pred = np.asarray(pred_idx, dtype=np.int64)
    db, q = _xy(utm_db, "utm_db"), _xy(utm_q, "utm_q")
    safe = np.where(pred >= 0, pred, 0)
    d2 = ((db[safe] - q[:, None, :]) ** 2).sum(-1)
    return (d2 <= float(radius) ** 2) & (pred >= 0)
