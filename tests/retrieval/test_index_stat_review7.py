"""Review 7: a database image replaced with its size and mtime kept (cp -p, rsync -a) is hashed again."""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np

from src.data.folders import load_folder
from src.retrieval.folder_search import open_database
from src.retrieval.index import _read_cache, _write, content_hashes
from tests.retrieval.test_retrieve_index import ScaledColour


def _bmp(path: Path, bgr) -> None:   # uncompressed: every 12x16 image has the same file size
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.full((12, 16, 3), bgr, np.uint8))


def _replace_keeping_size_and_mtime(path: Path, bgr, new_inode: bool) -> None:
    st = path.stat()
    time.sleep(0.05)   # a later ctime than the indexed one even on coarse (per-tick) file-system clocks
    src = path.parent / f"new_{path.name}"
    _bmp(src, bgr)
    assert src.stat().st_size == st.st_size
    os.utime(src, ns=(st.st_atime_ns, st.st_mtime_ns))
    if new_inode:
        os.replace(src, path)            # rsync -a: a temp file renamed over the old one
    else:
        shutil.copy2(src, path)          # cp -p: rewritten in place, mtime restored
        src.unlink()
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns


def test_content_hashes_sees_a_file_replaced_with_size_and_mtime_kept(tmp_path):
    for new_inode in (False, True):
        p = tmp_path / f"img_{new_inode}.bmp"
        _bmp(p, (10, 20, 30))
        (h0,), (s0,), n = content_hashes([str(p)])
        assert n == 1
        assert content_hashes([str(p)], {str(p): (*s0, h0)})[2] == 0          # unchanged: stored hash
        _replace_keeping_size_and_mtime(p, (200, 100, 50), new_inode)
        (h1,), _, n = content_hashes([str(p)], {str(p): (*s0, h0)})
        assert n == 1 and h1 != h0, f"new_inode={new_inode}: stale hash reused"
        # a cache of an older version stored (size, mtime_ns) only: hashed again (once), never trusted
        assert content_hashes([str(p)], {str(p): (s0[0], s0[1], h0)})[2] == 1


def test_replaced_image_gets_a_new_descriptor_and_old_caches_stay_readable(tmp_path):
    d = tmp_path / "db"
    for k, bgr in enumerate(((0, 0, 255), (0, 255, 0), (255, 0, 0), (90, 90, 90))):
        _bmp(d / f"{k}.bmp", bgr)
    m = ScaledColour()

    def open_db():
        return open_database(m, load_folder(d), image_size=(12, 16), progress=False, log=lambda s: None)

    first = open_db()
    _replace_keeping_size_and_mtime(d / "2.bmp", (255, 255, 0), new_inode=False)
    after = open_db()
    assert after.info["hashed"] == 1 and after.info["extracted"] == 1
    assert not np.allclose(after.descriptors[2], first.descriptors[2])
    np.testing.assert_array_equal(after.descriptors[[0, 1, 3]], first.descriptors[[0, 1, 3]])

    # an older cache (stats = [size, mtime_ns]) is read: every image hashed once, nothing re-extracted
    cache = _read_cache(after.path)
    meta = {**cache["meta"], "stats": [s[:2] for s in cache["meta"]["stats"]]}
    _write(after.path, cache["descriptors"], cache["valid"], cache["index"], meta)
    old = open_db()
    assert old.info["reused"] is True and old.info["hashed"] == 4 and old.info["extracted"] == 0
    np.testing.assert_array_equal(old.descriptors, after.descriptors)
    assert open_db().info["hashed"] == 0   # the stats were refreshed
