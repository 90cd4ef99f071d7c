"""Errors of read_name_table / read_positions_csv name the file's own line, blank rows counted."""
from __future__ import annotations

import pytest

from src.data.folders import POSITIONS_LAYOUT, read_name_table, read_positions_csv
from src.utils.errors import DataError


def test_bad_value_after_blank_rows_names_its_real_line(tmp_path):
    p = tmp_path / "pos.csv"
    p.write_text("name,east,north\n\n\na.png,1,2\n\nb.png,3,abc\n")   # the bad row is line 6
    with pytest.raises(DataError, match=r"line 6: north value 'abc' is not a number") as ei:
        read_positions_csv(p)
    assert str(p) in str(ei.value)
    with pytest.raises(DataError, match=r"line 6: "):
        read_name_table(p, {"east": ("east",), "north": ("north",)}, POSITIONS_LAYOUT)


def test_short_row_and_blank_lines_before_the_header(tmp_path):
    p = tmp_path / "pos.csv"
    p.write_text("\n\nname,east,north\na.png,1,2\n \n\nb.png,3\n")   # header on line 3, short row on line 7
    with pytest.raises(DataError, match=r"line 7 has 2 fields, expected 3"):
        read_positions_csv(p)


def test_lat_lon_range_and_duplicates_name_real_lines(tmp_path):
    p = tmp_path / "ll.csv"
    p.write_text("name,lat,lon\n\na.png,45,7\n\n\nb.png,95,7\n")
    with pytest.raises(DataError, match=r"line 6: lat/lon \(95.0, 7.0\) out of range"):
        read_positions_csv(p)
    q = tmp_path / "dup.csv"
    q.write_text("name,east,north\na.png,1,2\n\n\na.png,3,4\n")
    with pytest.raises(DataError, match=r"line 5: image 'a.png' is listed twice"):
        read_positions_csv(q)


def test_good_table_unchanged_by_blank_rows(tmp_path):
    p = tmp_path / "pos.csv"
    p.write_text("name,east,north\n\na.png,1,2\n\nsub\\b.png,3.5,-4\n")
    assert read_positions_csv(p) == ("en", {"a.png": (1.0, 2.0), "sub/b.png": (3.5, -4.0)})
