"""Build once, query many: database descriptors and search index cached next to the database.

One cache file per (model, image size, index kind) holds the descriptors of every database image,
their content hashes (SHA-1 of the file bytes), the file sizes / modification times that let a
later call skip re-hashing unchanged files, and (for faiss IVF/HNSW) the serialised index. It is
one ``.npz`` written to a temporary name and renamed, so an interrupted build never leaves a
half-written cache behind.

On a later call (:func:`load_or_build`):

* the same model (SHA-1 of its state dict and architecture), image size, index settings and image
  contents: the cache is loaded, nothing is extracted;
* images added, removed or changed (content hash): only the new / changed images are extracted,
  the descriptors of the others are reused, and the index is rebuilt and saved;
* another model or image size: another cache file (the old one stays for that model).

Location: ``<database>/.pdr_vpr_index/`` by default (hidden, so the image listing skips it) or
``cache_dir``; there the file name also holds a hash of the database folder (``scope``), so databases
sharing one ``cache_dir`` keep one cache file each.

A listed image that is not there (a broken symbolic link) or cannot be read gets the hash
:data:`MISSING`: with every image required it is an error naming it, else extraction skips it.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from src.retrieval.evaluation import AllSkipped
from src.utils.cache import prune, touch
from src.utils.errors import DataError
from src.utils.io import atomic_path

__all__ = ["DatabaseIndex", "load_or_build", "cache_dir_problem", "cache_dir_error", "model_fingerprint",
           "architecture_fingerprint", "content_hashes", "INDEX_KINDS", "CACHE_DIRNAME", "CACHE_VERSION", "MISSING"]

INDEX_KINDS = ("exact", "ivf", "hnsw", "auto")
CACHE_DIRNAME = ".pdr_vpr_index"
CACHE_VERSION = 2   #: 2: images decoded upright (EXIF Orientation applied), so caches of version 1 are rebuilt
MISSING = "missing"  #: the content hash of a listed image that is not there or cannot be read (never reused)


def architecture_fingerprint(model: torch.nn.Module) -> str:
    """SHA-1 (16 hex) of a model's structure: every sub-module's name, class and ``extra_repr`` (kernel sizes,
    strides, dilations, groups, ...). Architecture options that leave every weight's shape unchanged (MSGC
    ``strides`` / ``dilations``) change it; weights, ``requires_grad`` (``trainable_from``) and where the
    weights came from (``pretrained``, ``weights``, ``init_from``) do not."""
    h = hashlib.sha1()
    for name, m in model.named_modules():
        h.update(f"{name}|{type(m).__module__}.{type(m).__qualname__}|{m.extra_repr()}\n".encode())
    return h.hexdigest()[:16]


def model_fingerprint(model: torch.nn.Module) -> str:
    """SHA-1 (16 hex) of a model's state dict (names, dtypes, shapes and values) and its architecture
    (:func:`architecture_fingerprint`: the same weights in another architecture give other descriptors)."""
    h = hashlib.sha1()
    h.update(f"arch|{architecture_fingerprint(model)}|".encode())
    for name, t in sorted(model.state_dict().items()):
        t = t.detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}".encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    return h.hexdigest()[:16]


def _file_sha1(path: str) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def content_hashes(paths: Sequence[str], previous: dict[str, tuple] | None = None
                   ) -> tuple[list[str], list[tuple[int, int, int, int]], int]:
    """SHA-1 of each file; a file whose stat key equals ``previous[path][:-1]`` reuses the stored hash
    ``previous[path][-1]``. Returns (hashes, stats, number of files actually read).

    The stat key is (size, mtime_ns, inode, ctime_ns): size and mtime alone miss a file replaced by
    ``cp -p`` / ``rsync -a`` / ``tar x`` (same size, mtime restored), which has a new inode or ctime. A
    stored key of an older cache (size, mtime_ns) never matches: such files are hashed again, once."""
    previous = previous or {}
    hashes, stats, n_read = [], [], 0
    for p in paths:
        try:
            st = Path(p).stat()
        except OSError:   # a broken symbolic link, or removed since the listing: MISSING (extraction decides)
            hashes.append(MISSING)
            stats.append((-1, -1, -1, -1))
            continue
        stat = (int(st.st_size), int(st.st_mtime_ns), int(st.st_ino), int(st.st_ctime_ns))
        old = previous.get(p)
        if old is not None and tuple(old[:-1]) == stat:
            hashes.append(old[-1])
        else:
            try:
                hashes.append(_file_sha1(p))
            except OSError:
                hashes.append(MISSING)
            n_read += 1
        stats.append(stat)
    return hashes, stats, n_read


@dataclass
class DatabaseIndex:
    """Descriptors of a database and a search index over the valid ones.

    ``search(q, k)`` returns ``(dist_sq (M, k), idx (M, k))`` with ``idx`` into the database
    order (``-1`` = no hit).
    """

    descriptors: np.ndarray      #: (N, D) float32 (NaN rows: unreadable images with on_error=skip)
    valid: np.ndarray            #: (N,) bool
    kind: str                    #: "exact" | "ivf" | "hnsw"
    path: Path                   #: cache file
    info: dict[str, Any] = field(default_factory=dict)   #: reused, extracted, hashed, timings
    _index: Any = None

    def search(self, q: np.ndarray, k: int, device: str | torch.device | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        from src.retrieval.search import exact_topk

        q = np.ascontiguousarray(np.asarray(q, dtype=np.float32))
        ids = np.flatnonzero(self.valid)
        k = int(min(k, len(ids)))
        m = len(q)
        if k == 0 or m == 0:
            return np.full((m, max(k, 0)), np.inf, np.float32), np.full((m, max(k, 0)), -1, np.int64)
        if self._index is None:
            d, i = exact_topk(q, self.descriptors[ids], k, device=device)
        else:
            d, i = self._index.search(q, k)
            d = np.where(i >= 0, d, np.inf).astype(np.float32)
        out = np.where(i >= 0, ids[np.clip(i, 0, None)], -1)
        return d, out


def _build_search(desc: np.ndarray, kind: str, params: dict) -> tuple[str, Any]:
    from src.retrieval.search import build_index

    if kind == "auto":
        kind = "exact" if desc.size <= int(params.get("exact_limit", 2_000_000_000)) else "ivf"
    if kind == "exact" or len(desc) == 0:
        return "exact", None
    idx = build_index(desc, kind=kind, **{k: v for k, v in params.items() if k != "exact_limit"})
    return kind, idx


def _serialise(kind: str, index: Any) -> np.ndarray:
    if index is None:
        return np.zeros(0, np.uint8)
    import faiss

    return np.asarray(faiss.serialize_index(index.index), dtype=np.uint8)


def _deserialise(kind: str, blob: np.ndarray) -> Any:
    if kind == "exact" or blob.size == 0:
        return None
    import faiss

    from src.retrieval.search import FaissIndex

    return FaissIndex(faiss.deserialize_index(np.ascontiguousarray(blob)), kind)


def cache_dir_problem(cache_dir: str | Path) -> str | None:
    """Why the index cache cannot be written to ``cache_dir`` (it, or the first existing folder above it, is not a
    writable folder: a read-only database mount), or None. Checked before any descriptor is extracted."""
    anc = Path(cache_dir)
    try:
        while not os.path.lexists(anc) and anc != anc.parent:
            anc = anc.parent
        if not anc.is_dir():
            return f"{anc} is not a folder"
        if not os.access(anc, os.W_OK | os.X_OK):
            return f"folder {anc} is not writable"
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def cache_dir_error(cache_dir: str | Path, problem: str) -> DataError:
    """The one line for an index cache that cannot be written, pointing to ``cache_dir=``."""
    return DataError(cache_dir, f"cannot write the index cache ({problem}); set cache_dir= to a writable folder")


def _missing_problem(path: str) -> str:
    p = Path(path)
    if p.is_symlink() and not p.exists():
        return f"database image not found: a broken symbolic link (to {os.readlink(p)})"
    return "database image not found" if not p.exists() else "database image cannot be read"


def _read_cache(path: Path) -> dict[str, Any] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("version") != CACHE_VERSION:
                return None
            return {"meta": meta, "descriptors": z["descriptors"], "valid": z["valid"],
                    "index": z["index"]}
    except Exception:  # noqa: BLE001 - a corrupt or foreign cache is rebuilt, never trusted
        return None


def load_or_build(model: torch.nn.Module, paths: Sequence[str], names: Sequence[str], cache_dir: str | Path,
                  extract: Callable[[list[str]], tuple[np.ndarray, np.ndarray]], settings: dict[str, Any],
                  kind: str = "exact", index_params: dict[str, Any] | None = None, rebuild: bool = False,
                  log: Callable[[str], None] = print, require_all: bool = False,
                  scope: str | Path | None = None) -> DatabaseIndex:
    """Load the database index from ``cache_dir`` or (re)build it.

    Parameters
    ----------
    model : descriptor model (its state dict is fingerprinted).
    paths, names : absolute paths and names (relative to the database folder) of the images, in
        database order.
    cache_dir : folder of the cache files.
    extract : ``paths -> (descriptors (n, D) float32, valid (n,) bool)`` for the images to (re)compute.
    settings : everything else that changes descriptors (image size, ...): part of the cache key.
    kind : ``"exact"`` (default), ``"ivf"``, ``"hnsw"`` or ``"auto"`` (exact up to 2e9 floats).
    index_params : keyword arguments of :func:`src.retrieval.search.build_index` (checked first, one
        line naming a wrong one: :func:`~src.retrieval.search.check_index_params`).
    rebuild : ignore the cache.
    require_all : every image must be readable (``on_error="raise"``): a missing one is an error naming it.
    scope : the database folder, for a ``cache_dir`` that several databases may share: its hash is part of
        the cache file name (one file per database; the default cache inside the database needs none).
    """
    from src.retrieval.search import check_index_params, ivf_lists

    if kind not in INDEX_KINDS:
        raise DataError(None, f"index={kind!r} is not one of {INDEX_KINDS}")
    params = check_index_params(index_params)
    if kind == "ivf":   # more lists than images: said before any image is extracted
        ivf_lists(params.get("nlist"), len(paths))
    t0 = time.perf_counter()
    fp = model_fingerprint(model)
    key = {"model": fp, "settings": settings, "kind": kind, "params": params}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:12]
    cache_dir = Path(cache_dir)
    where = "" if scope is None else "_" + hashlib.sha1(str(Path(scope).resolve()).encode()).hexdigest()[:8]
    path = cache_dir / f"index_{fp}_{digest}{where}.npz"
    old = None if rebuild else _read_cache(path)
    prev = {}
    if old is not None and old["meta"].get("key") == key:
        m = old["meta"]
        prev = {p: (*s, h) for p, s, h in zip(m["paths"], m["stats"], m["hashes"])}
    else:
        old = None
    hashes, stats, n_hashed = content_hashes(list(paths), prev)
    if require_all and MISSING in hashes:
        p = paths[hashes.index(MISSING)]
        raise DataError(p, _missing_problem(p))
    info: dict[str, Any] = {"cache": str(path), "model": fp, "hashed": n_hashed, "num_db": len(paths)}
    # an image a skip-mode run could not read is tried again when every image is required (on_error=raise)
    complete = old is not None and (not require_all or bool(np.all(old["valid"])))
    if complete and old["meta"]["hashes"] == hashes and old["meta"]["names"] == list(names):
        kind_used = old["meta"]["kind"]
        index = _deserialise(kind_used, old["index"])
        info.update(reused=True, extracted=0, load_s=round(time.perf_counter() - t0, 3))
        if old["meta"]["stats"] != [list(s) for s in stats] and cache_dir_problem(cache_dir) is None:
            # touched, same bytes: refresh the stats only (a read-only cache is used as it is: the files are
            # hashed again next time, the result is the same)
            _write(path, old["descriptors"], old["valid"], old["index"], {**old["meta"], "paths": list(paths),
                                                                         "stats": [list(s) for s in stats]})
        touch(path)
        log(f"index: reused {path} ({len(paths)} images, model {fp})")
        return DatabaseIndex(old["descriptors"], old["valid"].astype(bool), kind_used, path, info, index)
    # which descriptors can be reused (same content hash, same model/settings)
    reuse: dict[str, int] = {}
    if old is not None:
        for j, h in enumerate(old["meta"]["hashes"]):
            if old["valid"][j]:
                reuse.setdefault(h, j)
    todo = [i for i, h in enumerate(hashes) if h not in reuse]
    problem = cache_dir_problem(cache_dir)   # said now, not after every descriptor has been extracted
    if problem is not None:
        raise cache_dir_error(cache_dir, problem)
    t1 = time.perf_counter()
    try:
        new_desc, new_valid = extract([paths[i] for i in todo]) if todo else (np.zeros((0, 0), np.float32),
                                                                              np.zeros(0, bool))
    except AllSkipped:
        if old is None:
            raise
        # skip mode, and none of the new images is readable: they stay invalid rows of the cached width
        new_desc = np.full((len(todo), old["descriptors"].shape[1]), np.nan, np.float32)
        new_valid = np.zeros(len(todo), bool)
    extract_s = time.perf_counter() - t1
    dim = new_desc.shape[1] if len(todo) and new_desc.size else (old["descriptors"].shape[1] if old is not None else 0)
    desc = np.full((len(paths), dim), np.nan, np.float32)
    valid = np.zeros(len(paths), bool)
    for i, h in enumerate(hashes):
        if h in reuse:
            desc[i], valid[i] = old["descriptors"][reuse[h]], True
    if todo:
        desc[todo] = new_desc
        valid[todo] = new_valid
    t2 = time.perf_counter()
    kind_used, index = _build_search(desc[valid], kind, params)
    build_s = time.perf_counter() - t2
    meta = {"version": CACHE_VERSION, "key": key, "kind": kind_used, "names": list(names), "paths": list(paths),
            "hashes": hashes, "stats": [list(s) for s in stats], "created": time.strftime("%Y-%m-%dT%H:%M:%S")}
    _write(path, desc, valid, _serialise(kind_used, index), meta)
    prune(cache_dir, "index_*.npz", protect=path)
    info.update(reused=False, extracted=len(todo), reused_descriptors=len(paths) - len(todo),
                extract_s=round(extract_s, 3), index_build_s=round(build_s, 3),
                total_s=round(time.perf_counter() - t0, 3))
    what = "built" if old is None else f"updated ({len(todo)} new or changed images)"
    log(f"index: {what} {path} ({len(paths)} images, {kind_used}, model {fp})")
    return DatabaseIndex(desc, valid, kind_used, path, info, index)


def _write(path: Path, desc: np.ndarray, valid: np.ndarray, index_blob: np.ndarray, meta: dict) -> None:
    buf = io.BytesIO()
    np.savez(buf, descriptors=desc, valid=valid, index=index_blob, meta=np.array(json.dumps(meta)))
    try:
        with atomic_path(path) as tmp:
            tmp.write_bytes(buf.getvalue())
    except OSError as exc:
        raise cache_dir_error(path.parent, str(exc.strerror or exc)) from None
