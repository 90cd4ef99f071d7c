"""The model observer's descriptor-cache key covers every database image, not only the first/last."""
from __future__ import annotations

import os

import numpy as np

from src.localization.observer import Database


def _db(tmp_path, n=4):
    paths = []
    for i in range(n):
        p = tmp_path / f"img{i}.png"
        p.write_bytes(b"A" * 100)
        paths.append(str(p))
    return Database(paths, np.zeros((n, 2)))


def test_key_changes_when_a_middle_image_changes(tmp_path):
    db = _db(tmp_path)
    k1 = db.key()
    assert db.key() == k1                                  # stable while nothing changes
    (tmp_path / "img1.png").write_bytes(b"B" * 5000)       # a middle image replaced (new size)
    assert db.key() != k1


def test_key_changes_when_only_a_middle_mtime_changes(tmp_path):
    db = _db(tmp_path)
    k1 = db.key()
    st = os.stat(tmp_path / "img2.png")
    os.utime(tmp_path / "img2.png", ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # same size, rewritten
    assert db.key() != k1


def test_key_changes_when_a_middle_image_goes_missing(tmp_path):
    db = _db(tmp_path)
    k1 = db.key()
    (tmp_path / "img1.png").unlink()
    assert db.key() != k1
