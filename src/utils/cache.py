"""Bounded on-disk caches: the most recently used entries stay, the oldest go.

Database descriptors (``src.localization.observer``) and search indexes
(``src.retrieval.index``) are cached per model and database. A new checkpoint makes a new
entry, so without a bound every training run would leave another few hundred MB behind.
:func:`prune` keeps the ``keep`` entries used last (a hit refreshes an entry's time with
:func:`touch`) and deletes the rest, and the temporary files that killed writers left (older than
an hour); a cache that cannot be written to is left as it is.
"""
from __future__ import annotations

import contextlib
import os
import stat
import time
from pathlib import Path

from src.utils.io import temp_glob

CACHE_KEEP = 8  # entries kept per cache folder and kind


def touch(path: str | Path) -> None:
    """Mark a cache entry as just used (its modification time is the recency :func:`prune` reads)."""
    with contextlib.suppress(OSError):
        os.utime(path)


def prune(folder: str | Path, pattern: str, keep: int = CACHE_KEEP, protect: str | Path | None = None) -> list[Path]:
    """Delete all but the ``keep`` most recently used files matching ``pattern`` in ``folder``.

    ``protect`` (the entry just written or read) is never deleted. Hidden files are no entries:
    the temporary files of :func:`src.utils.io.atomic_path` (``.tmp-XXXXXXXX<suffix>``, and
    ``.<name>.XXXXXXXX<suffix>`` of older versions) may be being written by another process.
    Those of this cache's writers (the suffix of ``pattern``) that were last modified more than
    :data:`TEMP_MAX_AGE_S` ago are left by a killed writer and are deleted too; younger ones never.
    Returns the deleted paths.
    """
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    folder = Path(folder)
    entries = []
    for p in folder.glob(pattern):
        if p.name.startswith("."):
            continue
        with contextlib.suppress(OSError):
            entries.append((p.stat().st_mtime_ns, p))
    entries.sort(reverse=True)
    keep_set = {p for _, p in entries[:keep]}
    if protect is not None:
        keep_set.add(Path(protect))
    gone = []
    for _, p in entries:
        if p not in keep_set:
            with contextlib.suppress(OSError):
                p.unlink()
                gone.append(p)
    return gone + _prune_stale_temps(folder, pattern)


#: A writer's temporary file untouched for this long (seconds, by mtime) belongs to a killed process.
TEMP_MAX_AGE_S = 3600.0


def _prune_stale_temps(folder: Path, pattern: str) -> list[Path]:
    suffix = Path(pattern).suffix  # "index_*.npz" -> ".npz"; "*" -> "" (then any of atomic_path's temps)
    globs = {temp_glob(suffix or "*"), f".{pattern}.{'?' * 8}{suffix}"}  # now; before the short names
    cutoff = time.time() - TEMP_MAX_AGE_S
    gone = []
    for p in sorted({p for g in globs for p in folder.glob(g)}):
        with contextlib.suppress(OSError):
            st = p.lstat()
            if stat.S_ISREG(st.st_mode) and st.st_mtime < cutoff:
                p.unlink()
                gone.append(p)
    return gone
