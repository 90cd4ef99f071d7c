"""The bounded cache: the most recently used entries survive, a hit refreshes an entry."""
from __future__ import annotations

import os

import pytest

from src.utils.cache import prune, touch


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


def test_temporary_files_of_atomic_writers_are_never_pruned(tmp_path):
    _entries(tmp_path, 3)
    tmp = tmp_path / ".e9.npy.abc123.npy"  # src.utils.io.atomic_path's name for an entry being written
    tmp.write_bytes(b"x")
    os.utime(tmp, ns=(1, 1))  # the oldest of all
    prune(tmp_path, "*.npy", keep=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == [".e9.npy.abc123.npy", "e2.npy"]
