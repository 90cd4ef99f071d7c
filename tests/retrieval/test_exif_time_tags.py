"""EXIF times without DateTimeOriginal: the offset and sub-seconds of the date tag that is used."""
from __future__ import annotations

import datetime as dt

import pytest
from PIL import ExifTags, Image

from src.data.folders import exif_datetime


def _with(path, ifd0=None, sub=None):
    ex = Image.Exif()
    for tag, v in (ifd0 or {}).items():
        ex[tag] = v
    s = ex.get_ifd(ExifTags.IFD.Exif)
    for tag, v in (sub or {}).items():
        s[tag] = v
    Image.new("RGB", (8, 8)).save(path, exif=ex)
    return path


UTC_10H = dt.datetime(2024, 5, 1, 10, 0, 0, tzinfo=dt.timezone.utc).timestamp()


def test_digitized_uses_its_own_offset_and_subsec(tmp_path):
    p = _with(tmp_path / "d.jpg", sub={36868: "2024:05:01 12:00:00", 36882: "+02:00", 37522: "25",
                                       36881: "-05:00", 37521: "9"})  # Original's tags, without its date
    assert exif_datetime(p) == pytest.approx(UTC_10H + 0.25)


def test_datetime_uses_offset_time_and_subsec_time(tmp_path):
    p = _with(tmp_path / "t.jpg", ifd0={306: "2024:05:01 12:00:00"}, sub={36880: "+02:00", 37520: "5"})
    assert exif_datetime(p) == pytest.approx(UTC_10H + 0.5)


def test_original_still_first(tmp_path):
    p = _with(tmp_path / "o.jpg", ifd0={306: "2030:01:01 00:00:00"},
              sub={36867: "2024:05:01 11:00:00", 36881: "+01:00", 36868: "2031:01:01 00:00:00", 36882: "+09:00"})
    assert exif_datetime(p) == pytest.approx(UTC_10H)
