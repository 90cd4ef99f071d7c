"""Review round 9 of src.data.folders: EXIF GPS/time of TIFF files, a single query file that is a link,
a folder reached both directly and through a link."""
from __future__ import annotations

import datetime as dt
import os

import numpy as np
import pytest
from PIL import Image

from src.data.folders import exif_datetime, exif_gps, list_images, load_folder
from tests.data.test_folders_review import gps_dms

LL = (48.8566, 2.3522)
WHEN = "2024:05:01 10:00:00"


def _geotagged(path, fmt):
    ex = Image.Exif()
    ex[0x8825] = {1: "N", 2: gps_dms(LL[0]), 3: "E", 4: gps_dms(LL[1])}
    ex[0x8769] = {36867: WHEN}
    Image.new("RGB", (16, 12), (90, 120, 30)).save(path, format=fmt, exif=ex.tobytes())
    return path


@pytest.mark.parametrize("name, fmt", [("a.jpg", "JPEG"), ("a.tif", "TIFF"), ("a.tiff", "TIFF")])
def test_exif_gps_and_time_of_tiff_are_read(tmp_path, name, fmt):
    p = _geotagged(tmp_path / name, fmt)
    want_t = dt.datetime(2024, 5, 1, 10, tzinfo=dt.timezone.utc).timestamp()
    assert exif_gps(p) == pytest.approx(LL, abs=1e-6)
    assert exif_datetime(p) == want_t
    f = load_folder(tmp_path)
    assert f.kind == ["ll"] and f.source == ["exif"]
    np.testing.assert_allclose(f.raw[0], LL, atol=1e-6)


def test_single_query_file_that_is_a_link_keeps_its_name(tmp_path):
    (tmp_path / "store").mkdir()
    (tmp_path / "photos").mkdir()
    Image.new("RGB", (16, 12)).save(tmp_path / "store" / "DSC_0001.jpg")
    os.symlink("../store/DSC_0001.jpg", tmp_path / "photos" / "walk_01.jpg")
    f = load_folder(tmp_path / "photos" / "walk_01.jpg", what="queries")
    assert f.names == ["walk_01.jpg"]
    assert f.root == (tmp_path / "photos").resolve()
    assert f.paths == [str((tmp_path / "photos").resolve() / "walk_01.jpg")]
    with Image.open(f.paths[0]) as im:
        assert im.size == (16, 12)


def test_folder_reached_directly_and_by_a_sibling_link_keeps_its_own_name(tmp_path):
    (tmp_path / "zurich").mkdir()
    Image.new("RGB", (16, 12)).save(tmp_path / "zurich" / "img1.jpg")
    os.symlink("zurich", tmp_path / "current")                  # sorts before the real folder
    (tmp_path / "positions.csv").write_text("name,east,north\nzurich/img1.jpg,10,20\n")
    f = load_folder(tmp_path, what="database")
    assert f.names == ["zurich/img1.jpg"]
    assert f.source == ["csv"] and f.unmatched_csv_rows == 0
    np.testing.assert_allclose(f.raw, [[10, 20]])


def test_folder_reached_directly_and_by_a_deeper_link_keeps_its_own_name(tmp_path):
    db = tmp_path / "db"
    (db / "a").mkdir(parents=True)
    (db / "z" / "sub").mkdir(parents=True)
    Image.new("RGB", (16, 12)).save(db / "z" / "sub" / "img1.jpg")
    os.symlink("../z", db / "a" / "cur")                       # walked (under a/) before z/ itself
    os.symlink("../../z", db / "z" / "sub" / "up")              # a loop inside the real folder
    (tmp_path / "elsewhere" / "deep").mkdir(parents=True)        # reached only through a link: still listed
    Image.new("RGB", (16, 12)).save(tmp_path / "elsewhere" / "deep" / "img2.jpg")
    os.symlink(tmp_path / "elsewhere", db / "a" / "other")
    assert [p.relative_to(db).as_posix() for p in list_images(db)] == ["a/other/deep/img2.jpg", "z/sub/img1.jpg"]
