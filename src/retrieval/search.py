"""Nearest-neighbour search over global descriptors (squared L2).

Exact search (:func:`exact_topk`) is a blocked matmul + top-k in torch: memory is bounded by
``q_block x db_block`` float32 distances (64 MB by default; the numpy backend adds a quarter of that
for its argpartition indices), never a full distance matrix and never float64. Measured on this
project's 2-core Xeon with 4096-D descriptors (benchmarks/bench_retrieval.py, best of 3, 2 threads,
machine shared): Pitts30k-test scale 6,816 x 10,000: torch 2.1 s, numpy 3.1 s, faiss ``IndexFlatL2``
4.0 s; Tokyo 24/7 scale 315 x 75,984: torch 0.8 s, numpy 1.05 s, faiss 2.1 s (faiss also copies the
1.2 GB database). So ``backend="auto"`` means torch; ``"faiss"`` and ``"numpy"`` remain selectable
for comparison. faiss stays in use for approximate indexes (:func:`build_index` with ``kind="ivf"`` /
``"hnsw"``) when a database is too large for exact search (and for k-means elsewhere).

Distances are ``||q||^2 + ||d||^2 - 2 q.d`` in float32 clamped at 0, as faiss computes them.
"""
from __future__ import annotations

import math
import numbers
from typing import Any, Mapping

import numpy as np
import torch

from src.utils.errors import DataError

BACKENDS = ("auto", "torch", "faiss", "numpy")
#: the settings of ``index_params`` (keyword arguments of :func:`build_index`) and the least value of each
#: (``hnsw_m=1`` crashes faiss); ``nlist`` may also be null (the default number of lists)
INDEX_PARAMS = {"nlist": 1, "nprobe": 1, "hnsw_m": 2, "ef_search": 1, "ef_construction": 1, "max_train": 1,
                "seed": 0, "exact_limit": 1}
_FAISS_INT = ("hnsw_m", "ef_search", "ef_construction")   # C ints inside faiss


def _as_f32(x: Any) -> np.ndarray | torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.detach().to(torch.float32)
    return np.ascontiguousarray(np.asarray(x, dtype=np.float32))


def _check(q: Any, db: Any) -> None:
    if q.ndim != 2 or db.ndim != 2 or q.shape[1] != db.shape[1]:
        raise ValueError(f"query {tuple(q.shape)} and database {tuple(db.shape)} must be (M,D) and (N,D)")


def _topk_torch(q: torch.Tensor, db: torch.Tensor, k: int, q_block: int, db_block: int
                ) -> tuple[torch.Tensor, torch.Tensor]:
    m, n = q.shape[0], db.shape[0]
    out_d = torch.empty((m, k), dtype=torch.float32, device=q.device)
    out_i = torch.empty((m, k), dtype=torch.int64, device=q.device)
    # squared norms summed directly (a norm's sqrt, squared back, is off by rounding: a self-distance
    # of 5e-7, not 0, and ties that are no longer ties), in row chunks of <= 2 MB: no database-sized
    # temporary as a whole (db * db) would be, and cache-sized (as fast as the norm; 4096-row chunks
    # were 7x slower, measured on one core)
    db_sq = torch.empty(n, dtype=torch.float32, device=db.device)
    step = max(1, min(q_block * db_block, 1 << 19) // max(1, db.shape[1]))
    for ds in range(0, n, step):
        dbb = db[ds:ds + step]
        torch.sum(dbb * dbb, dim=1, out=db_sq[ds:ds + step])
    for qs in range(0, m, q_block):
        qb = q[qs:qs + q_block]
        qb_sq = (qb * qb).sum(1, keepdim=True)
        best_d = best_i = None
        for ds in range(0, n, db_block):
            dbb = db[ds:ds + db_block]
            d = torch.addmm(db_sq[ds:ds + db_block].unsqueeze(0), qb, dbb.T, beta=1.0, alpha=-2.0)
            d.add_(qb_sq).clamp_(min=0.0)
            kk = min(k, d.shape[1])
            v, i = torch.topk(d, kk, dim=1, largest=False, sorted=False)
            i += ds
            if best_d is None:
                best_d, best_i = v, i
            else:
                cat_d, cat_i = torch.cat([best_d, v], 1), torch.cat([best_i, i], 1)
                kk = min(k, cat_d.shape[1])
                best_d, sel = torch.topk(cat_d, kk, dim=1, largest=False, sorted=False)
                best_i = torch.gather(cat_i, 1, sel)
            del d
        # final ordering: by distance, ties by index (stable, deterministic)
        order = torch.argsort(best_i, dim=1)
        best_d, best_i = torch.gather(best_d, 1, order), torch.gather(best_i, 1, order)
        order = torch.argsort(best_d, dim=1, stable=True)
        out_d[qs:qs + q_block] = torch.gather(best_d, 1, order)
        out_i[qs:qs + q_block] = torch.gather(best_i, 1, order)
    return out_d, out_i


def _topk_numpy(q: np.ndarray, db: np.ndarray, k: int, q_block: int, db_block: int
                ) -> tuple[np.ndarray, np.ndarray]:
    m, n = q.shape[0], db.shape[0]
    out_d = np.empty((m, k), np.float32)
    out_i = np.empty((m, k), np.int64)
    db_sq = np.einsum("ij,ij->i", db, db)
    for qs in range(0, m, q_block):
        qb = q[qs:qs + q_block]
        qb_sq = np.einsum("ij,ij->i", qb, qb)[:, None]
        cand_d, cand_i = [], []
        for ds in range(0, n, db_block):
            d = qb @ db[ds:ds + db_block].T
            d *= -2.0
            d += qb_sq
            d += db_sq[None, ds:ds + db_block]
            np.maximum(d, 0.0, out=d)
            kk = min(k, d.shape[1])
            if kk < d.shape[1]:
                # in 8 row chunks: argpartition's int64 indices of a whole block would be twice the size
                # of ``d``, a chunk's are a quarter of it (each row's result is the same either way)
                part = np.empty((d.shape[0], kk), np.int64)
                step = -(-d.shape[0] // 8)
                for r in range(0, d.shape[0], step):
                    part[r:r + step] = np.argpartition(d[r:r + step], kk - 1, axis=1)[:, :kk]
            else:
                part = np.broadcast_to(np.arange(d.shape[1]), d.shape).copy()
            cand_d.append(np.take_along_axis(d, part, 1))
            cand_i.append(part + ds)
            del d, part   # before the next block's ``d`` is allocated
        cd, ci = np.concatenate(cand_d, 1), np.concatenate(cand_i, 1)
        order = np.lexsort((ci, cd), axis=1)[:, :k] if cd.shape[1] else np.zeros((len(qb), 0), np.int64)
        out_d[qs:qs + q_block] = np.take_along_axis(cd, order, 1)
        out_i[qs:qs + q_block] = np.take_along_axis(ci, order, 1)
    return out_d, out_i


def _topk_faiss(q: np.ndarray, db: np.ndarray, k: int, db_block: int) -> tuple[np.ndarray, np.ndarray]:
    import faiss

    index = faiss.IndexFlatL2(db.shape[1])
    index.add(db)
    d, i = index.search(q, k)
    return d.astype(np.float32, copy=False), i.astype(np.int64, copy=False)


def exact_topk(q: Any, db: Any, k: int, backend: str = "auto", q_block: int = 1024,
               db_block: int = 16384, device: str | torch.device | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Exact k nearest database descriptors of every query (squared L2).

    Parameters
    ----------
    q : (M, D) queries, numpy or torch (converted to float32).
    db : (N, D) database.
    k : neighbours per query; clipped to N.
    backend : ``"auto"`` (= torch, measured fastest here), ``"torch"``, ``"numpy"`` or ``"faiss"``.
    q_block, db_block : block sizes; peak extra memory ~ ``q_block * db_block * 4`` bytes (numpy
        backend: ~ ``q_block * db_block * 5`` bytes, with its argpartition indices; faiss: a copy of the
        database) + the float32 copies of inputs that are not float32 already.
    device : torch device for the torch backend (default: the device of ``q`` if it is a tensor,
        else CPU).

    Returns
    -------
    dist_sq : (M, k) float32, ascending; ties among the returned items ordered by database index
        (which of several database items tied at the k-th distance is returned depends on the
        backend and the blocks: only exactly duplicated descriptors tie).
    idx : (M, k) int64.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    q, db = _as_f32(q), _as_f32(db)
    _check(q, db)
    m, n = q.shape[0], db.shape[0]
    k = int(min(k, n))
    if m == 0 or k <= 0:
        return np.zeros((m, max(k, 0)), np.float32), np.zeros((m, max(k, 0)), np.int64)
    if backend in ("auto", "torch"):
        qt = q if isinstance(q, torch.Tensor) else torch.from_numpy(q)
        dbt = db if isinstance(db, torch.Tensor) else torch.from_numpy(db)
        dev = torch.device(device) if device is not None else qt.device
        with torch.no_grad():
            d, i = _topk_torch(qt.to(dev), dbt.to(dev), k, q_block, db_block)
        return d.cpu().numpy(), i.cpu().numpy()
    qn = q.cpu().numpy() if isinstance(q, torch.Tensor) else q
    dbn = db.cpu().numpy() if isinstance(db, torch.Tensor) else db
    if backend == "numpy":
        return _topk_numpy(np.ascontiguousarray(qn), np.ascontiguousarray(dbn), k, q_block, db_block)
    return _topk_faiss(np.ascontiguousarray(qn), np.ascontiguousarray(dbn), k, db_block)


class ExactIndex:
    """Exact index with the faiss-like ``add`` / ``search`` interface, backed by :func:`exact_topk`."""

    def __init__(self, db: Any | None = None, backend: str = "auto", **kw: Any):
        self.backend = backend
        self.kw = kw
        self._db: list[np.ndarray] = []
        if db is not None:
            self.add(db)

    @property
    def ntotal(self) -> int:
        return sum(len(b) for b in self._db)

    def add(self, db: Any) -> None:
        """Append (N, D) descriptors, held as a copy (as faiss does): changing the caller's array afterwards
        does not change the index."""
        a = np.ascontiguousarray(np.asarray(db, dtype=np.float32))
        if a is db or not a.flags.owndata:  # the caller's own buffer (or a view of it): not converted, so copy
            a = a.copy()
        self._db.append(a)

    def search(self, q: Any, k: int) -> tuple[np.ndarray, np.ndarray]:
        if not self._db:
            raise ValueError("ExactIndex.search: the index is empty (add database descriptors first)")
        db = self._db[0] if len(self._db) == 1 else np.concatenate(self._db)
        return exact_topk(q, db, k, backend=self.backend, **self.kw)


class FaissIndex:
    """Thin wrapper of a faiss index returning ``(float32 dist_sq, int64 idx)``; ``-1`` = no hit."""

    def __init__(self, index: Any, kind: str, refs: tuple = ()):
        self.index = index
        self.kind = kind
        self._refs = refs  # keeps e.g. the IVF coarse quantizer alive as long as the index

    @property
    def ntotal(self) -> int:
        return int(self.index.ntotal)

    def search(self, q: Any, k: int) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(np.asarray(q, dtype=np.float32))
        d, i = self.index.search(q, int(min(k, self.ntotal)))
        return d.astype(np.float32, copy=False), i.astype(np.int64, copy=False)


def check_index_params(params: Any) -> dict[str, Any]:
    """``index_params`` (a mapping or None) as a dict, or one :class:`DataError` line naming the setting:
    only the keys of :data:`INDEX_PARAMS`, each a whole number at least its least value (``nlist`` may be
    None). ``backend`` is not one: it only applies to exact search, which takes no index."""
    if params is None:
        return {}
    if not isinstance(params, Mapping):
        raise DataError(None, f"index_params={params!r}: expected a mapping of index settings "
                              f"({', '.join(INDEX_PARAMS)}) or null")
    out = dict(params)
    for key, v in out.items():
        if key not in INDEX_PARAMS:
            raise DataError(None, f"index_params.{key}={v!r}: not an index setting; expected one of "
                                  + ", ".join(INDEX_PARAMS))
        if key == "nlist" and v is None:
            continue
        lo = INDEX_PARAMS[key]
        hi = 2**31 - 1 if key in _FAISS_INT else None
        if not isinstance(v, numbers.Integral) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise DataError(None, f"index_params.{key}={v!r}: expected an integer {rng}"
                                  + (" or null (the default)" if key == "nlist" else ""))
    if out.get("nlist") is not None and "max_train" in out and out["nlist"] > out["max_train"]:
        raise DataError(None, f"index_params.max_train={out['max_train']}: fewer training vectors than the "
                              f"{out['nlist']} lists (index_params.nlist); give max_train >= {out['nlist']}")
    return out


def ivf_lists(nlist: int | None, n: int) -> int:
    """The number of IVF lists for ``n`` database vectors: ``nlist``, or (None) the default ``4 sqrt(n)``
    but at most ``n / 39`` and at least 1; an ``nlist`` above ``n`` is one :class:`DataError` line."""
    default = max(1, min(n // 39, round(4 * math.sqrt(n))))
    if nlist is None:
        return default
    if nlist > n:
        raise DataError(None, f"index_params.nlist={nlist}: more lists than the {n} database descriptors; "
                              f"give at most {n}, or leave it unset (here {default})")
    return int(nlist)


def build_index(db: Any, kind: str = "exact", nlist: int | None = None, nprobe: int = 16,
                hnsw_m: int = 32, ef_search: int = 128, ef_construction: int = 80,
                max_train: int = 100_000, seed: int = 0, backend: str = "auto",
                exact_limit: int = 2_000_000_000) -> ExactIndex | FaissIndex:
    """Index over database descriptors with ``.search(q, k) -> (dist_sq, idx)``.

    Parameters
    ----------
    db : (N, D) float32 descriptors.
    kind : ``"exact"`` (blocked exact search, :func:`exact_topk`), ``"flat"`` (faiss IndexFlatL2),
        ``"ivf"`` (faiss IndexIVFFlat, ``nlist`` lists, default (None) ``4 sqrt(N)`` but at most ``N / 39``
        and at least 1; ``nprobe`` probed), ``"hnsw"`` (faiss IndexHNSWFlat with ``hnsw_m`` links) or
        ``"auto"`` (exact while ``N * D <= exact_limit`` float32 values (8 GB), else IVF).
    max_train : vectors used to train the IVF coarse quantizer (random subset, ``seed``).

    The settings are checked as ``index_params`` (:func:`check_index_params`), and an ``nlist`` of more
    lists than there are vectors to train on (``N``, or ``max_train``) is one :class:`DataError` line.
    """
    check_index_params({"nlist": nlist, "nprobe": nprobe, "hnsw_m": hnsw_m, "ef_search": ef_search,
                        "ef_construction": ef_construction, "max_train": max_train, "seed": seed,
                        "exact_limit": exact_limit})
    db = np.ascontiguousarray(np.asarray(db, dtype=np.float32))
    if db.ndim != 2:
        raise ValueError(f"database must be (N, D), got {db.shape}")
    n, dim = db.shape
    if kind == "auto":
        kind = "exact" if n * dim <= exact_limit else "ivf"
    if kind == "exact":
        return ExactIndex(db, backend=backend)
    import faiss

    refs: tuple = ()
    if kind == "flat":
        index = faiss.IndexFlatL2(dim)
    elif kind == "ivf":
        given = nlist is not None
        nlist = ivf_lists(nlist, n)
        if nlist > max_train:
            raise DataError(None, f"index_params.max_train={max_train}: fewer training vectors than the {nlist} "
                                  f"lists (index_params.nlist{'' if given else ', the default'}); "
                                  f"give max_train >= {nlist}")
        quantizer = faiss.IndexFlatL2(dim)
        index = faiss.IndexIVFFlat(quantizer, dim, nlist, faiss.METRIC_L2)
        rng = np.random.default_rng(seed)
        train = db if n <= max_train else db[np.sort(rng.choice(n, max_train, replace=False))]
        index.train(train)
        index.nprobe = int(min(nprobe, nlist))
        refs = (quantizer,)
    elif kind == "hnsw":
        index = faiss.IndexHNSWFlat(dim, int(hnsw_m))
        index.hnsw.efConstruction = int(ef_construction)
        index.hnsw.efSearch = int(ef_search)
    else:
        raise ValueError(f"index kind must be exact, flat, ivf, hnsw or auto, got {kind!r}")
    index.add(db)
    return FaissIndex(index, kind, refs)
