"""Drop a package's numba on-disk cache when any of its jitted sources changed.

numba's ``cache=True`` keys a cached kernel on its *own* file's modification time only. A kernel that
inlines or calls a jitted helper from another file (``src.pdr.kernel`` calls ``src.pdr.fastmath`` and
``src.pdr.madgwick``; ``src.pdr.hde`` calls ``src.pdr.kernel._wrap``) keeps running the helper's old code
after that file changes (a ``git pull``, an edit), silently. :func:`drop_if_stale` hashes the given
sources together and removes the package's ``__pycache__/*.nbi`` / ``*.nbc`` files when the hash differs
from the one recorded beside them, so every kernel is compiled afresh once. Call it before the first
jitted call (numba compiles lazily, so at package import is early enough).
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Sequence

__all__ = ["drop_if_stale"]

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


def drop_if_stale(package_dir: str | Path, modules: Sequence[str]) -> bool:
    """Remove ``package_dir/__pycache__``'s numba cache files if ``modules``' sources changed since the
    stamp was written; write the new stamp. Returns whether files were dropped. A cache folder that cannot
    be written is left alone (numba then falls back to its own user-wide cache location)."""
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
