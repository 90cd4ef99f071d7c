"""Positions of a user's own images: CSV (east/north, lat/lon), @UTM names, EXIF GPS; EXIF times."""
from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pytest
from PIL import ExifTags, Image
from PIL.TiffImagePlugin import IFDRational

from src.data.folders import exif_datetime, exif_gps, load_folder, to_local
from src.utils.geo import wgs84_to_en
from src.utils.errors import DataError


def _img(path: Path, value: int = 128, gps: tuple[float, float] | None = None, when: str | None = None,
         offset: str | None = None) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    im = Image.fromarray(np.full((12, 16, 3), value, np.uint8))
    exif = Image.Exif()
    if gps is not None:
        g = exif.get_ifd(ExifTags.IFD.GPSInfo)
        lat, lon = gps

        def dms(v: float):
            v = abs(v)
            d, m = int(v), int((abs(v) - int(v)) * 60)
            s = (v - d - m / 60) * 3600
            return (IFDRational(d, 1), IFDRational(m, 1), IFDRational(round(s * 10000), 10000))

        g[1], g[2], g[3], g[4] = ("N" if lat >= 0 else "S"), dms(lat), ("E" if lon >= 0 else "W"), dms(lon)
    if when is not None:
        sub = exif.get_ifd(ExifTags.IFD.Exif)
        sub[36867] = when
        if offset:
            sub[36881] = offset
    im.save(path, exif=exif) if (gps or when) else im.save(path)
    return path


def test_exif_gps_and_time_read_back(tmp_path):
    p = _img(tmp_path / "a.jpg", gps=(-33.870094, 151.208472), when="2024:05:01 10:15:03", offset="+02:00")
    lat, lon = exif_gps(p)
    assert lat == pytest.approx(-33.870094, abs=1e-6) and lon == pytest.approx(151.208472, abs=1e-6)
    utc = dt.datetime(2024, 5, 1, 8, 15, 3, tzinfo=dt.timezone.utc).timestamp()
    assert exif_datetime(p) == pytest.approx(utc)
    plain = _img(tmp_path / "b.jpg")
    assert exif_gps(plain) is None and exif_datetime(plain) is None


def test_exif_folder_positions_in_local_metres(tmp_path):
    origin = (40.4406, -79.9959)
    lls = [origin, (40.4410, -79.9959), (40.4406, -79.9950)]
    for i, ll in enumerate(lls):
        _img(tmp_path / "db" / f"{i}.jpg", 50 * i, gps=ll)
    _img(tmp_path / "db" / "nogps.jpg", 7)
    db = load_folder(tmp_path / "db")
    assert db.source == ["exif", "exif", "exif", ""]
    assert to_local(db) == pytest.approx(origin)
    expect = wgs84_to_en(np.array([p[0] for p in lls]), np.array([p[1] for p in lls]), *origin)
    np.testing.assert_allclose(db.xy[:3], expect, atol=0.05)
    assert db.xy[1, 1] == pytest.approx(44.4, abs=0.5)      # 0.0004 deg of latitude ~ 44 m north
    assert np.isnan(db.xy[3]).all()
    assert "1 without a position" in db.summary("database")


def test_csv_east_north_and_lat_lon(tmp_path):
    for i in range(3):
        _img(tmp_path / "db" / "sub" / f"{i}.png", 40 * i)
    (tmp_path / "db" / "positions.csv").write_text("name,east,north\nsub/0.png,585010.5,4477020\n1.png,585030,4477040\n"
                                                   "missing.png,1,2\n")
    db = load_folder(tmp_path / "db")
    to_local(db)
    np.testing.assert_allclose(db.xy[:2], [[585010.5, 4477020.0], [585030.0, 4477040.0]])
    assert db.source == ["csv", "csv", ""] and db.unmatched_csv_rows == 1
    (tmp_path / "q").mkdir()
    _img(tmp_path / "q" / "x.jpg")
    (tmp_path / "q" / "where.csv").write_text("file,Latitude,Longitude\nx.jpg,40.0,-80.0\n")
    q = load_folder(tmp_path / "q")
    assert q.kind == ["ll"]
    to_local(db, q)   # searched, not scored: lat/lon queries against a metric database (one note says why)
    assert q.kind == [""] and "latitude/longitude but the database's are metres" in q.notes[0]


def test_utm_names_and_order_of_preference(tmp_path):
    d = tmp_path / "db"
    _img(d / "@585100.0@4477200.0@17@T@40.44@-79.99@.jpg", 10, gps=(40.0, -80.0))
    _img(d / "@585300.0@4477400.0@17@T@@.jpg", 20)
    _img(d / "z.jpg", 30)
    db = load_folder(d)
    to_local(db)
    assert db.source == ["utm", "utm", ""]                   # @UTM name before EXIF GPS
    np.testing.assert_allclose(db.xy[:2], [[585100, 4477200], [585300, 4477400]])
    (d / "pos.csv").write_text("name,easting,northing\n@585300.0@4477400.0@17@T@@.jpg,1,2\nz.jpg,3,4\n")
    db = load_folder(d)                                      # CSV before @UTM names
    to_local(db)
    assert db.source == ["utm", "csv", "csv"]
    np.testing.assert_allclose(db.xy, [[585100, 4477200], [1, 2], [3, 4]])


def test_bad_inputs_name_the_file(tmp_path):
    d = tmp_path / "db"
    _img(d / "a.jpg")
    (d / "p.csv").write_text("name,east,north\na.jpg,12,abc\n")
    with pytest.raises(DataError, match=r"p\.csv: line 2: north value 'abc' is not a number"):
        load_folder(d)
    (d / "p.csv").write_text("name,foo\na.jpg,1\n")
    with pytest.raises(DataError, match=r"p\.csv: header .* has no 'east' column"):
        load_folder(d, csv_path=d / "p.csv")     # given: checked; found beside the images: skipped with a note
    assert "not a positions CSV" in load_folder(d).notes[0]
    (d / "q.csv").write_text("name,east,north\n")
    with pytest.raises(DataError, match="2 CSV files"):
        load_folder(d)
    with pytest.raises(DataError, match="folder or image not found"):
        load_folder(tmp_path / "nope", what="database")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no images found"):
        load_folder(tmp_path / "empty")
    m = tmp_path / "mixed"
    _img(m / "@1.0@2.0@.jpg")
    _img(m / "g.jpg", gps=(40.0, -80.0))
    with pytest.raises(DataError, match="1 images have latitude/longitude positions and 1 metric"):
        load_folder(m)
