"""The bounded cache: the most recently used entries survive, a hit refreshes an entry."""
from __future__ import annotations

import os
import time

import pytest

from src.utils import cache
from src.utils.cache import prune, touch
from src.utils.io import atomic_path


def _entries(tmp_path, n):
    paths = []
    for i in range(n):
        p = tmp_path / f"e{i}.npy"
        p.write_bytes(b"x")
        t = 10**18 + i * 10**9  # e0 oldest
        os.utime(p, ns=(t, t))
        paths.append(p)
    return paths


def test_prune_keeps_the_newest_and_spares_other_kinds(tmp_path):
    _entries(tmp_path, 5)
    (tmp_path / "notes.txt").write_text("not a cache entry")
    gone = prune(tmp_path, "*.npy", keep=3)
    assert sorted(p.name for p in gone) == ["e0.npy", "e1.npy"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e2.npy", "e3.npy", "e4.npy", "notes.txt"]


def test_a_touched_entry_counts_as_recent_and_protect_is_never_deleted(tmp_path):
    paths = _entries(tmp_path, 4)
    touch(paths[0])  # a hit on the oldest one: now the newest
    prune(tmp_path, "*.npy", keep=2, protect=paths[1])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e0.npy", "e1.npy", "e3.npy"]


def test_keep_must_be_positive(tmp_path):
    with pytest.raises(ValueError, match="keep"):
        prune(tmp_path, "*.npy", keep=0)


def test_temporary_files_being_written_are_never_pruned(tmp_path):
    _entries(tmp_path, 3)
    legacy = tmp_path / ".e9.npy.abc12345.npy"  # the name older versions of atomic_path gave an entry's temp
    legacy.write_bytes(b"x")
    with atomic_path(tmp_path / "e9.npy") as tmp:  # another process writing an entry right now
        tmp.write_bytes(b"x")
        prune(tmp_path, "*.npy", keep=1)
        assert tmp.exists() and legacy.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".e9.npy.abc12345.npy", "e2.npy", "e9.npy"]


def test_temporary_files_of_killed_writers_are_pruned_after_an_hour(tmp_path):
    _entries(tmp_path, 2)
    with atomic_path(tmp_path / "e8.npy") as tmp:  # the name atomic_path really uses
        name = tmp.name
    stale_now = tmp_path / name                    # left by a writer killed mid-write
    stale_old = tmp_path / ".e7.npy.k3j4h5l6.npy"   # ... by an older version
    young = tmp_path / ".tmp-abcd1234.npy"
    other_kind = tmp_path / ".tmp-abcd1234.npz"     # another cache's temp
    unrelated = tmp_path / ".keep.npy"
    old = time.time() - cache.TEMP_MAX_AGE_S - 60
    for p in (stale_now, stale_old, young, other_kind, unrelated):
        p.write_bytes(b"x" * 10)
        if p is not young:
            os.utime(p, (old, old))
    os.utime(young, (time.time() - cache.TEMP_MAX_AGE_S + 60,) * 2)  # 59 min: may still be written
    gone = prune(tmp_path, "*.npy", keep=5)
    assert sorted(p.name for p in gone) == sorted([stale_now.name, stale_old.name])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [".keep.npy", ".tmp-abcd1234.npy", ".tmp-abcd1234.npz", "e0.npy", "e1.npy", "e8.npy"])
    # a cache with a name pattern: its own old temps (suffix .npz) go, the .npy cache's stay
    assert [p.name for p in prune(tmp_path, "index_*.npz")] == [".tmp-abcd1234.npz"]
