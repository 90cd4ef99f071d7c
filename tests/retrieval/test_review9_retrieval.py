"""Review 9, folder retrieval: on_error=skip with no readable query / database image (one line, not a
traceback), a broken symbolic link in the database, one cache file per database in a shared cache_dir,
skipped database images recorded (and counted on a cache hit), grid thumbnails decoded as the descriptors."""
from __future__ import annotations

import json
import os

import numpy as np
import pytest
from PIL import Image

from src.retrieval.folder_search import retrieve_folders
from src.utils.errors import DataError
from tests.retrieval.test_retrieve_index import ScaledColour

COLOURS = [(200, 0, 0), (0, 200, 0), (0, 0, 200)]


def _folder(d, names=("a.png", "b.png", "c.png")):
    d.mkdir(parents=True, exist_ok=True)
    for n, c in zip(names, COLOURS):
        Image.new("RGB", (16, 12), c).save(d / n)
    return d


def _run(db, q, tmp_path, logs=None, **kw):
    kw = {"on_error": "skip", "grids": False, **kw}
    return retrieve_folders(ScaledColour(), db, q, k=2, output_dir=tmp_path / "out", image_size=(12, 16),
                            progress=False, recall_ns=(1,), log=(logs.append if logs is not None else lambda s: None),
                            **kw)


def test_no_query_readable_writes_every_query_unreadable(tmp_path):
    db, q = _folder(tmp_path / "db"), tmp_path / "q"
    q.mkdir()
    (q / "IMG_0001.jpg").write_bytes(b"")
    logs: list[str] = []
    rep = _run(db, q / "IMG_0001.jpg", tmp_path, logs, grids=True)
    assert rep["results"] == [{"query": "IMG_0001.jpg", "position": None, "readable": False, "top": [],
                               "grid": "IMG_0001.png"}]
    assert rep["recall"] is None and (tmp_path / "out" / "grids" / "IMG_0001.png").is_file()
    assert json.loads((tmp_path / "out" / "retrieval.json").read_text())["results"][0]["readable"] is False
    assert "queries: none of the 1 query images could be read (skipped); no results" in logs


def test_no_database_image_readable_is_one_line_naming_the_folder(tmp_path):
    db, q = tmp_path / "db", _folder(tmp_path / "q")
    db.mkdir()
    (db / "a.jpg").write_bytes(b"")
    (db / "b.png").write_text("not an image")
    with pytest.raises(DataError, match=r"db: none of the 2 database images could be read") as err:
        _run(db, q, tmp_path)
    assert str(err.value).startswith(str(db)) and "\n" not in str(err.value)


def test_broken_symlink_in_database_skipped_or_named(tmp_path):
    db, q = _folder(tmp_path / "db"), _folder(tmp_path / "q", ("a.png",))
    os.symlink(tmp_path / "unmounted" / "IMG_0001.jpg", db / "IMG_0001.jpg")
    rep = _run(db, q, tmp_path)
    assert rep["num_db"] == 4 and rep["num_db_readable"] == 3 and rep["db_skipped"] == ["IMG_0001.jpg"]
    assert rep["results"][0]["top"][0]["name"] == "a.png"
    with pytest.raises(DataError, match=r"IMG_0001\.jpg: database image not found: a broken symbolic link "
                                        r"\(to .*unmounted/IMG_0001\.jpg\)"):
        _run(db, q, tmp_path, on_error="raise")


def test_shared_cache_dir_keeps_one_cache_file_per_database(tmp_path):
    d1, d2 = _folder(tmp_path / "db1"), _folder(tmp_path / "db2", ("x.png", "y.png", "z.png"))
    q, cache = _folder(tmp_path / "q", ("a.png",)), tmp_path / "cache"
    runs = [_run(d, q, tmp_path, cache_dir=cache)["index"] for d in (d1, d2, d1, d2)]
    assert [r["extracted"] for r in runs] == [3, 3, 0, 0] and [r["reused"] for r in runs] == [False, False, True, True]
    assert len(list(cache.glob("index_*.npz"))) == 2 and runs[0]["cache"] != runs[1]["cache"]
    # the default cache inside the database has no folder hash: a moved database folder keeps its cache
    own = _run(d1, q, tmp_path)["index"]["cache"]
    assert os.path.basename(own).count("_") == 2


def test_skipped_database_images_recorded_and_counted_on_a_cache_hit(tmp_path):
    db, q = _folder(tmp_path / "db"), _folder(tmp_path / "q", ("a.png",))
    (db / "d.jpg").write_bytes(b"")
    for run in (1, 2):
        logs: list[str] = []
        rep = _run(db, q, tmp_path, logs)
        assert rep["index"]["reused"] is (run == 2)
        saved = json.loads((tmp_path / "out" / "retrieval.json").read_text())
        assert (saved["num_db"], saved["num_db_readable"], saved["db_skipped"]) == (4, 3, ["d.jpg"])
        assert "database: 1 of 4 images unreadable, skipped (not searched): d.jpg" in logs


def test_grid_thumbnail_of_oriented_tiff_is_the_decoded_image(tmp_path):
    import cv2

    from src.data.images import load_image
    from src.retrieval.visualize import _thumb

    img = Image.new("RGB", (160, 120), (200, 40, 40))
    img.paste((40, 40, 200), (0, 0, 80, 120))          # left half blue: the orientation shows in the thumbnail
    ex = Image.Exif()
    ex[0x0112] = 6
    p = tmp_path / "orient6.tif"
    img.save(p, exif=ex.tobytes())
    t = _thumb(str(p), (96, 128))
    np.testing.assert_array_equal(t, cv2.resize(np.asarray(load_image(p)), (128, 96), interpolation=cv2.INTER_AREA))
    assert tuple(t[10, 64]) == (40, 40, 200) and tuple(t[85, 64]) == (200, 40, 40)   # upright: blue on top
    assert (_thumb(str(tmp_path / "none.jpg"), (96, 128))[48, 10] == 64).all()          # missing: the grey tile


def test_rerun_removes_only_the_grids_a_previous_run_wrote(tmp_path):
    """Review 9: every *.png already in <output>/grids/ counted as a previous run's grid, so a user's figures
    there were deleted (all of them, and the folder, with grids=false)."""
    from tests.retrieval.test_outputs_review7 import _folders, _retrieve

    db, q = _folders(tmp_path)
    out = tmp_path / "out"
    (out / "grids").mkdir(parents=True)
    Image.new("RGB", (8, 8), (1, 2, 3)).save(out / "grids" / "fig1_my_figure.png")
    rep = _retrieve(db, q, out)
    written = sorted(r["grid"] for r in rep["results"])
    assert written and sorted(p.name for p in (out / "grids").iterdir()) == sorted(written + ["fig1_my_figure.png"])
    _retrieve(db, q, out, grids=False)   # the run's own grids go, the user's figure stays
    assert sorted(p.name for p in (out / "grids").iterdir()) == ["fig1_my_figure.png"]
