"""Review 7: a killed force=true regeneration's .tmp-/.old- folders are removed on the reuse path too."""
from __future__ import annotations

import fcntl
import os
import subprocess
import sys

from src.data.synthetic import prepare, read_manifest

from .test_synthetic_prepare import SMALLER


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_reuse_removes_dead_leftovers_keeps_live_ones(tmp_path):
    root = tmp_path / "syn"
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    mtime = (root / "manifest.json").stat().st_mtime_ns
    (tmp_path / ".syn.lock").unlink()
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)   # no leftovers: no lock file written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["syn"]
    dead = _dead_pid()
    dead_tmp = tmp_path / f".syn.tmp-{dead}-abcdef12"        # a killed `force=true` regeneration
    dead_old = tmp_path / f".syn.old-{dead}-12345678"
    older_old = tmp_path / ".syn.old-0badcafe"                # an older version's name (no pid)
    live_tmp = tmp_path / f".syn.tmp-{os.getpid()}-fedcba98"  # a running process's folder
    other = tmp_path / f".syn2.tmp-{dead}-abcdef12"           # another root's
    for d in (dead_tmp, dead_old, older_old, live_tmp, other):
        (d / "datasets").mkdir(parents=True)
        (d / "datasets" / "x.mat").write_bytes(b"partial")

    # the lock is held (by another open file: flock conflicts as between processes): the reuse neither
    # waits nor removes anything
    with open(tmp_path / ".syn.lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        assert prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False) == root
        assert dead_tmp.is_dir() and dead_old.is_dir() and older_old.is_dir()
        fcntl.flock(fh, fcntl.LOCK_UN)

    assert prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False) == root   # reuse
    assert (root / "manifest.json").stat().st_mtime_ns == mtime                              # not regenerated
    assert not dead_tmp.exists() and not dead_old.exists() and not older_old.exists()
    assert live_tmp.is_dir() and other.is_dir()
    assert read_manifest(root)["config"]["queries_test"] == SMALLER["queries_test"]

