"""Drop a package's numba on-disk cache when any of its jitted sources changed.

numba's ``cache=True`` keys a cached kernel on its *own* file's modification time only. A kernel that
inlines or calls a jitted helper from another file (``src.pdr.kernel`` calls ``src.pdr.fastmath`` and
``src.pdr.madgwick``; ``src.pdr.hde`` calls ``src.pdr.kernel._wrap``) keeps running the helper's old code
after that file changes (a ``git pull``, an edit), silently. :func:`drop_if_stale` hashes the given
sources together and removes the package's ``__pycache__/*.nbi`` / ``*.nbc`` files when the hash differs
from the one recorded beside them, so every kernel is compiled afresh once. Call it before the first
jitted call (numba compiles lazily, so at package import is early enough).

A cache is only a speed-up, so a kernel that cannot be *saved* to it (``ulimit -f``, a full disk, a
read-only or vanished cache folder) is still compiled and run: :func:`cache_saves_nonfatal` (installed by
:func:`drop_if_stale`) turns the OSError of numba's cache save into "not cached this time". Without it the
save's ``OSError: [Errno 27] File too large`` ended the whole command with numba's traceback, and only
when the cache was cold -- so the run's own one-line error about its outputs never came.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Sequence

__all__ = ["drop_if_stale", "cache_saves_nonfatal"]

STAMP = "numba-sources.sha256"


def sources_hash(package_dir: Path, modules: Sequence[str]) -> str:
    """sha256 over the named modules' bytes (``<package_dir>/<module>.py``), in the given order."""
    h = hashlib.sha256()
    for m in modules:
        h.update(m.encode() + b"\0")
        try:
            h.update((package_dir / f"{m}.py").read_bytes())
        except OSError:
            h.update(b"<missing>")
    return h.hexdigest()


def cache_saves_nonfatal() -> bool:
    """Make a failed numba cache save non-fatal for every ``cache=True`` kernel of this process: the OSError
    of ``Cache.save_overload`` (EFBIG under ``ulimit -f``, ENOSPC, EACCES, EROFS ...) is swallowed and the
    compiled kernel is used as it is, just not cached (numba removes its own temporary file; the next run
    compiles again). Loading is unchanged: numba already treats an unreadable cache entry as a miss.
    Idempotent; returns whether the hook is in place (False without numba)."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - numba is a dependency; nothing to guard without it
        return False
    cls = caching.Cache
    if getattr(cls.save_overload, "_pdr_vpr_nonfatal", False):
        return True
    save = cls.save_overload

    def save_overload(self, sig, data):
        try:
            save(self, sig, data)
        except OSError:  # a cache is a speed-up: the kernel is compiled and runs uncached
            pass

    save_overload._pdr_vpr_nonfatal = True  # type: ignore[attr-defined]
    save_overload.__wrapped__ = save  # type: ignore[attr-defined]
    save_overload.__doc__ = save.__doc__
    cls.save_overload = save_overload
    return True


def drop_if_stale(package_dir: str | Path, modules: Sequence[str]) -> bool:
    """Remove ``package_dir/__pycache__``'s numba cache files if ``modules``' sources changed since the
    stamp was written; write the new stamp. Returns whether files were dropped. A cache folder that cannot
    be written is left alone (numba then falls back to its own user-wide cache location). Also makes a
    failed cache save non-fatal (:func:`cache_saves_nonfatal`), as this runs before the first jitted call."""
    cache_saves_nonfatal()
    package_dir = Path(package_dir)
    cache = package_dir / "__pycache__"
    digest = sources_hash(package_dir, modules)
    stamp = cache / STAMP
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    dropped = False
    try:
        cache.mkdir(exist_ok=True)
        for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            try:
                f.unlink()
                dropped = True
            except FileNotFoundError:  # another process dropped it first
                pass
        tmp = cache / f".{STAMP}.{os.getpid()}.tmp"
        tmp.write_text(digest + "\n")
        os.replace(tmp, stamp)
    except OSError:
        return dropped
    return dropped
