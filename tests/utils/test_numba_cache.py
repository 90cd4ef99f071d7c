"""src.utils.numba_cache: a change to a jitted helper in another file reaches the cached kernel."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from src.utils.numba_cache import drop_if_stale

REPO = Path(__file__).resolve().parents[2]

INIT = '''
from pathlib import Path
import os
if os.environ.get("GUARD") == "1":
    from src.utils.numba_cache import drop_if_stale
    drop_if_stale(Path(__file__).parent, ("helper", "kern"))
'''
KERN = '''
import numba as nb
from jitpkg.helper import value
@nb.njit(cache=True)
def run():
    return value() + 0.5
'''


def _package(root, value):
    pkg = root / "jitpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text(INIT)
    (pkg / "helper.py").write_text(textwrap.dedent(f"""
        import numba as nb
        @nb.njit(cache=True)
        def value():
            return {value}
    """))
    (pkg / "kern.py").write_text(KERN)


def _run(root, guard):
    env = dict(os.environ, GUARD=guard, PYTHONPATH=os.pathsep.join([str(root), str(REPO)]))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", "from jitpkg.kern import run; print(run())"], cwd=root, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return float(out.stdout.strip())


def test_helper_change_reaches_the_cached_kernel(tmp_path):
    _package(tmp_path, 1.0)
    assert _run(tmp_path, "1") == 1.5
    _package(tmp_path, 2.0)                      # the helper's file changes, the kernel's does not
    assert _run(tmp_path, "0") == 1.5            # numba alone: the stale cached kernel
    assert _run(tmp_path, "1") == 2.5            # the guard drops the cache: the new helper is compiled in


def test_drop_only_when_sources_change(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / "a.f-1.py311.nbi").write_bytes(b"i")
    (cache / "a.f-1.py311.1.nbc").write_bytes(b"c")
    (cache / "a.cpython-311.pyc").write_bytes(b"p")
    assert drop_if_stale(tmp_path, ["a"])         # no stamp yet: dropped
    assert sorted(p.name for p in cache.iterdir()) == ["a.cpython-311.pyc", "numba-sources.sha256"]
    (cache / "a.f-1.py311.nbi").write_bytes(b"i")
    assert not drop_if_stale(tmp_path, ["a"])     # same sources: kept
    assert (cache / "a.f-1.py311.nbi").exists()
    (tmp_path / "a.py").write_text("x = 2\n")
    assert drop_if_stale(tmp_path, ["a"])
    assert not (cache / "a.f-1.py311.nbi").exists()
