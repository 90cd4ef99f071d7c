"""``@UTM`` file names with NaN/inf easting or northing: one line naming the file."""
from __future__ import annotations

import pytest
from PIL import Image

from src.data.sources import load_utm_folders, parse_utm_name
from src.utils.errors import DataError


@pytest.mark.parametrize("name", ["@nan@200@17@S@.jpg", "@100@inf@17@S@.jpg", "@-inf@nan@.jpg"])
def test_parse_utm_name_rejects_non_finite_fields(name):
    with pytest.raises(DataError, match=rf"{name}: @UTM file name: easting/northing .* are not finite"):
        parse_utm_name(f"x/{name}")
    assert parse_utm_name("x/@1.5@-2.25@17@T@.jpg") == (1.5, -2.25)


def test_load_utm_folders_names_the_file(tmp_path):
    base = tmp_path / "images" / "test"
    for sub, name in (("database", "@100@200@17@S@.jpg"), ("database", "@nan@200@17@S@.jpg"),
                      ("queries", "@100@201@17@S@.jpg")):
        (base / sub).mkdir(parents=True, exist_ok=True)
        Image.new("RGB", (8, 8)).save(base / sub / name)
    with pytest.raises(DataError, match=r"database/@nan@200@17@S@\.jpg: @UTM file name: .* not finite"):
        load_utm_folders(tmp_path, "test")
