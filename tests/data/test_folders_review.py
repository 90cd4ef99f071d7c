"""Review fixes of the user-folder readers (src.data.folders, src.data.sources, src.data.places365):
an unrelated CSV beside the photos, folder links, non-UTF-8 text files, mixed frames, file suffixes,
names with spaces, the origin check."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from PIL import ExifTags, Image
from PIL.TiffImagePlugin import IFDRational

from src.data.folders import check_origin, list_images, load_folder, read_positions_csv, to_local
from src.data.places365 import Places365FileList
from src.data.sources import _list_images, load_utm_folders
from src.utils.errors import DataError


def gps_dms(v: float) -> tuple[IFDRational, IFDRational, IFDRational]:
    """|v| degrees as the EXIF GPS (degrees, minutes, seconds) rationals."""
    v = abs(v)
    d, m = int(v), int((v - int(v)) * 60)
    return (IFDRational(d, 1), IFDRational(m, 1), IFDRational(round((v - d - m / 60) * 3600 * 10000), 10000))


def _img(path: Path, value: int = 128, gps: tuple[float, float] | None = None, fmt: str | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    im = Image.fromarray(np.full((12, 16, 3), value, np.uint8))
    if gps is None:
        im.save(path, format=fmt)
        return path
    exif = Image.Exif()
    g = exif.get_ifd(ExifTags.IFD.GPSInfo)
    g[1], g[2], g[3], g[4] = "N", gps_dms(gps[0]), "E", gps_dms(gps[1])
    im.save(path, format=fmt, exif=exif)
    return path


# --- (1) an unrelated CSV beside the photos -------------------------------------------------------

def test_found_times_csv_is_skipped_with_a_note(tmp_path):
    d = tmp_path / "photos"
    _img(d / "IMG_0.jpg")
    _img(d / "IMG_1.jpg")
    (d / "photo_times.csv").write_text("name,t\nIMG_0.jpg,12.5\nIMG_1.jpg,40.0\n")   # src.localize's times CSV
    f = load_folder(d, what="queries")
    assert f.csv_path is None and f.kind == ["", ""]
    assert len(f.notes) == 1 and "skipped photo_times.csv" in f.notes[0] and "name,t" in f.notes[0]
    lines = f.summary("queries").splitlines()
    assert len(lines) == 2 and lines[1].startswith("note: queries: skipped photo_times.csv")


def test_csv_none_means_no_csv_and_a_given_csv_is_still_checked(tmp_path):
    d = tmp_path / "db"
    _img(d / "a.jpg")
    (d / "pos.csv").write_text("name,east,north\na.jpg,1,2\n")
    assert load_folder(d).source == ["csv"]
    f = load_folder(d, csv_path="none")
    assert f.source == [""] and f.csv_path is None and not f.notes
    (d / "pos.csv").write_text("name,t\na.jpg,1\n")
    with pytest.raises(DataError, match=r"pos\.csv: header .* has no 'east' column"):
        load_folder(d, csv_path=d / "pos.csv")                  # given explicitly: an error, not a skip
    (d / "pos.csv").write_text("name;east;north\na.jpg;1;2\n")  # meant as positions: still an error
    with pytest.raises(DataError, match="no name column"):
        load_folder(d)


# --- (2) folder links -----------------------------------------------------------------------------

def test_linked_sub_folders_are_followed_once(tmp_path):
    _img(tmp_path / "store" / "partA" / "@1@2@.jpg")
    _img(tmp_path / "store" / "partB" / "@3@4@.jpg")
    db = tmp_path / "db"
    _img(db / "@5@6@.jpg")
    os.symlink(tmp_path / "store" / "partA", db / "partA")
    os.symlink(tmp_path / "store" / "partB", db / "partB")
    os.symlink(tmp_path / "store" / "partA", db / "again")      # the same real folder twice: listed once
    os.symlink(db, tmp_path / "store" / "partB" / "loop")       # a loop back to the top
    want = ["@5@6@.jpg", "again/@1@2@.jpg", "partB/@3@4@.jpg"]
    assert [p.relative_to(db).as_posix() for p in list_images(db)] == want
    assert [p.relative_to(db).as_posix() for p in _list_images(db)] == want
    f = load_folder(db)
    assert f.names == want and f.source == ["utm"] * 3


# --- (3) non-UTF-8 text files ---------------------------------------------------------------------

@pytest.mark.parametrize("data, byte, offset", [
    (b"name,east,north\ncaf\xe9.jpg,1,2\na.jpg,3,4\n", "0xe9", 19),          # latin-1 / cp1252
    ("name,east,north\na.jpg,1,2\n".encode("utf-16"), "0xff", 0),           # UTF-16 with its BOM
    (b"\xef\xbb\xbfname,east,north\ncaf\xe9.jpg,1,2\n", "0xe9", 22),        # UTF-8 BOM, then latin-1
])
def test_non_utf8_positions_csv_is_one_line(tmp_path, data, byte, offset):
    _img(tmp_path / "a.jpg")
    (tmp_path / "pos.csv").write_bytes(data)
    msg = f"pos.csv: not UTF-8 text (byte {byte} at offset {offset}); save it as UTF-8"
    with pytest.raises(DataError, match=msg.replace("(", r"\(").replace(")", r"\)")):
        load_folder(tmp_path)
    with pytest.raises(DataError, match="not UTF-8 text"):
        read_positions_csv(tmp_path / "pos.csv")


def test_csv_reader_error_is_one_line(tmp_path):
    _img(tmp_path / "a.jpg")
    (tmp_path / "pos.csv").write_text("name,east,north\na.jpg,1," + "2" * 200_000 + "\n")
    with pytest.raises(DataError, match=r"pos\.csv: line 2: not readable as CSV"):
        load_folder(tmp_path)


def _places(root: Path) -> None:
    root.mkdir()
    (root / "categories_places365.txt").write_text("/a/airfield 0\n/b/bakery 1\n")
    (root / "places365_train_standard.txt").write_text("/a/airfield/1.jpg 0\n")
    (root / "data_256_standard").mkdir()


def test_non_utf8_places365_lists_are_one_line(tmp_path):
    _places(tmp_path / "p")
    assert len(Places365FileList(tmp_path / "p")) == 1
    (tmp_path / "p" / "categories_places365.txt").write_bytes(b"\xef\xbb\xbf/a/airfield 0\n/b/bakery 1\n")  # BOM
    assert Places365FileList(tmp_path / "p").classes == ["/a/airfield", "/b/bakery"]
    (tmp_path / "p" / "categories_places365.txt").write_bytes(b"/c/caf\xe9 0\n/b/bakery 1\n")
    with pytest.raises(DataError, match=r"categories_places365\.txt: not UTF-8 text \(byte 0xe9 at offset 6\)"):
        Places365FileList(tmp_path / "p")
    _places(tmp_path / "q")
    (tmp_path / "q" / "places365_train_standard.txt").write_bytes(b"/c/caf\xe9/1.jpg 0\n")
    with pytest.raises(DataError, match=r"places365_train_standard\.txt: not UTF-8 text \(byte 0xe9 at offset 6\)"):
        Places365FileList(tmp_path / "q")


# --- (6) every image suffix in the benchmark layout -----------------------------------------------

def test_utm_folders_keep_every_image_suffix(tmp_path):
    base = "@0584825.96@4476945.61@17@T@040.44@-079.99@@@@@@@@@"
    db = tmp_path / "images" / "test" / "database"
    for i, (ext, fmt) in enumerate([(".jpg", "JPEG"), (".Jpg", "JPEG"), (".webp", "WEBP"), (".tif", "TIFF")]):
        _img(db / f"@{584825 + i}.0@4476945.61@17@T@@@@@@@@@@@{ext}", fmt=fmt)
    _img(tmp_path / "images" / "test" / "queries" / f"{base}.jpg")
    s = load_utm_folders(tmp_path, "test")
    assert s.num_db == 4 == len(load_folder(db))
    assert sorted(Path(p).suffix for p in s.db_paths) == [".Jpg", ".jpg", ".tif", ".webp"]
    np.testing.assert_allclose(np.sort(s.utm_db[:, 0]), [584825, 584826, 584827, 584828])


# --- (7) phone photos (EXIF lat/lon) against an @UTM database -------------------------------------

def test_queries_in_another_frame_are_unscored_with_a_note(tmp_path):
    _img(tmp_path / "db" / "@382284.78@3946975.19@54@S@35.65929@139.69838@.png", fmt="PNG")
    _img(tmp_path / "q" / "00010.jpg", gps=(35.6593, 139.6984))
    db, q = load_folder(tmp_path / "db"), load_folder(tmp_path / "q")
    assert q.kind == ["ll"]
    assert to_local(db, q) is None                                # no error: retrieval needs no query position
    assert q.kind == [""] and not q.has_position.any() and np.isnan(q.xy).all()
    np.testing.assert_allclose(db.xy, [[382284.78, 3946975.19]])
    assert len(q.notes) == 1 and "latitude/longitude but the database's are metres" in q.notes[0]
    assert "not scored" in q.summary("queries").splitlines()[-1]


# --- (8) names as written -------------------------------------------------------------------------

def test_csv_names_match_as_written_then_stripped(tmp_path):
    _img(tmp_path / " my photo.jpg", 10)
    _img(tmp_path / "b.jpg", 20)
    (tmp_path / "pos.csv").write_text("name,east,north\n my photo.jpg,1,2\nb.jpg ,3,4\n")
    f = load_folder(tmp_path)
    assert f.names == [" my photo.jpg", "b.jpg"] and f.source == ["csv", "csv"] and f.unmatched_csv_rows == 0
    np.testing.assert_allclose(f.raw, [[1, 2], [3, 4]])
    (tmp_path / "pos.csv").write_text("name,east,north\nb.jpg,1,2\n b.jpg,3,4\n")   # one image, two rows
    with pytest.raises(DataError, match="'b.jpg' is listed twice"):
        load_folder(tmp_path)


# --- (4) the origin of lat/lon frames -------------------------------------------------------------

@pytest.mark.parametrize("bad", [[35.66], [95, 0], [float("nan"), 0], [0, 181], "35,139", [True, 0]])
def test_bad_origin_is_one_line(tmp_path, bad):
    with pytest.raises(DataError, match=r"origin_wgs84=.*: expected \[lat, lon\] in degrees"):
        check_origin(bad)
    _img(tmp_path / "g.jpg", gps=(40.0, 10.0))
    with pytest.raises(DataError, match="origin_wgs84="):
        to_local(load_folder(tmp_path), origin_wgs84=bad)


def test_good_origin_is_used(tmp_path):
    assert check_origin(None) is None and check_origin((35.5, -139)) == (35.5, -139.0)
    _img(tmp_path / "g.jpg", gps=(40.0, 10.0))
    f = load_folder(tmp_path)
    assert to_local(f, origin_wgs84=[40.0, 10.0]) == (40.0, 10.0)
    np.testing.assert_allclose(f.xy, [[0.0, 0.0]], atol=1.0)
