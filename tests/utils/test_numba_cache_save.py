"""src.utils.numba_cache.cache_saves_nonfatal: a numba kernel whose cache save fails (``ulimit -f``, a full
disk) is still compiled and run (before: numba's ``OSError: [Errno 27] File too large`` ended the command,
only when the cache was cold)."""
from __future__ import annotations

import os
import resource
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

KERNEL = textwrap.dedent("""
    from numba import njit

    @njit(cache=True)
    def plus_one(x):
        return x + 1.0
""")


def _run(tmp_path: Path, hook: bool) -> subprocess.CompletedProcess:
    """A fresh numba cache and a 1-byte file-size limit: the cache index cannot be written."""
    (tmp_path / "kern_under_limit.py").write_text(KERNEL)
    cache = tmp_path / ("cache-hooked" if hook else "cache-plain")
    cache.mkdir()
    code = ("from src.utils.numba_cache import cache_saves_nonfatal; cache_saves_nonfatal(); " if hook else "") + \
        "import kern_under_limit as k; print(k.plus_one(1.0), k.plus_one(2.5))"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (1, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))

    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONDONTWRITEBYTECODE": "1",
           "PYTHONPATH": os.pathsep.join([str(tmp_path), str(REPO)])}
    return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          preexec_fn=limit, env=env)


def test_a_failed_cache_save_is_not_fatal(tmp_path):
    p = _run(tmp_path, hook=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["2.0", "3.5"]
    assert "Traceback" not in p.stderr and "File too large" not in p.stderr
    saved = [f.name for f in (tmp_path / "cache-hooked").rglob("*") if f.is_file()]
    assert not [n for n in saved if n.endswith((".nbi", ".nbc"))], saved  # the save did fail: nothing cached
    assert not [n for n in saved if ".tmp." in n], saved                   # and left no temporary behind


def test_without_the_hook_the_same_save_ends_the_process(tmp_path):
    """The setting above does reach numba's failing save (so the first test proves the hook, not the limit)."""
    p = _run(tmp_path, hook=False)
    assert p.returncode != 0 and "File too large" in p.stderr, (p.returncode, p.stderr[-500:])


def test_the_hook_is_installed_once_and_keeps_numbas_save():
    from numba.core import caching

    from src.utils.numba_cache import cache_saves_nonfatal

    assert cache_saves_nonfatal() and cache_saves_nonfatal()
    save = caching.Cache.save_overload
    assert save._pdr_vpr_nonfatal and not getattr(save.__wrapped__, "_pdr_vpr_nonfatal", False)
