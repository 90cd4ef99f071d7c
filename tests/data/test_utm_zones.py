"""``@UTM`` names from two UTM zones or hemispheres are not one metric frame: one line naming both zones.

Names as deep-visual-geo-localization-benchmark writes them (``utm.from_latlon`` of each image's own
position): at 12E (the 32/33 boundary) two images 15 m apart are 447 km apart in their eastings; at the
equator two images 11 m apart are 10,000 km apart in their northings.
"""
from __future__ import annotations

import re

import numpy as np
import pytest
from PIL import Image

from src.data.folders import load_folder, to_local
from src.data.sources import load_utm_folders, parse_utm_name, parse_utm_zone
from src.utils.errors import DataError

# (database name, query name): ~15 m apart across zones 32|33 at lat 48, ~11 m across the equator at lon 3.2
ACROSS_ZONES = ("@723768.46@5320655.50@32@U@48.0000000@11.9999000@@@@@@@@.jpg",
                "@276231.54@5320655.50@33@U@48.0000000@12.0001000@@@@@@@@.jpg")
ACROSS_EQUATOR = ("@522255.04@5.53@31@N@0.0000500@3.2000000@@@@@@@@.jpg",
                  "@522255.04@9999994.47@31@M@-0.0000500@3.2000000@@@@@@@@.jpg")
ONE_ZONE = ("@585380.92@4477283.54@17@T@40.4449@-80.0014@@@@@@@@.jpg",
            "@585390.92@4477290.54@17@T@40.4450@-80.0013@@@@@@@@.jpg")


def _write(folder, *names):
    folder.mkdir(parents=True, exist_ok=True)
    for n in names:
        Image.new("RGB", (8, 8)).save(folder / n)


def _split(tmp_path, db_names, q_names):
    base = tmp_path / "images" / "test"
    _write(base / "database", *db_names)
    _write(base / "queries", *q_names)
    return base


def test_parse_utm_zone():
    assert parse_utm_zone("x/" + ONE_ZONE[0]) == (17, "N")
    assert parse_utm_zone(ACROSS_EQUATOR[1]) == (31, "S")
    assert parse_utm_zone("@1@2@32U@.jpg") == (32, "N")
    assert parse_utm_zone("@1@2@54@S@.jpg") == (54, "N")   # band S (32-40 N): Tokyo
    assert parse_utm_zone("@1@2@.jpg") == (None, None)
    assert parse_utm_zone("@1@2@17@.jpg") == (17, None)
    assert parse_utm_name(ACROSS_ZONES[1]) == (276231.54, 5320655.50)   # unchanged


@pytest.mark.parametrize("pair, zones", [(ACROSS_ZONES, "32N .* and 33N"), (ACROSS_EQUATOR, "31N .* and 31S")])
def test_load_utm_folders_rejects_a_split_across_zones(tmp_path, pair, zones):
    base = _split(tmp_path, [pair[0]], [pair[1]])
    with pytest.raises(DataError, match=rf"^{re.escape(str(base))}: database and queries: @UTM names span "
                                        rf"UTM zones {zones} \(queries/@.*not metric -- use one zone "
                                        r"\(re-project\) or a CSV of positions$") as e:
        load_utm_folders(tmp_path, "test")
    assert "\n" not in str(e.value)


def test_load_utm_folders_one_zone_unchanged(tmp_path):
    # zoned names and names without a zone (@east@north@ only) load together, positions as written
    _split(tmp_path, [ONE_ZONE[0], "@585000@4477000@.jpg"], [ONE_ZONE[1]])
    src = load_utm_folders(tmp_path, "test")
    np.testing.assert_array_equal(src.utm_db, [[585000.0, 4477000.0], [585380.92, 4477283.54]])
    np.testing.assert_array_equal(src.utm_q, [[585390.92, 4477290.54]])


def test_load_folder_rejects_one_folder_across_zones(tmp_path):
    _write(tmp_path / "db", *ACROSS_ZONES)
    with pytest.raises(DataError, match=rf"^{re.escape(str(tmp_path / 'db'))}: database: @UTM names span UTM "
                                        r"zones 33N \(@276231.*\) and 32N \(@723768"):   # sorted by name
        load_folder(tmp_path / "db", what="database")


@pytest.mark.parametrize("pair, zones", [(ACROSS_ZONES, "32N .* and 33N"), (ACROSS_EQUATOR, "31N .* and 31S")])
def test_to_local_rejects_database_and_queries_in_two_zones(tmp_path, pair, zones):
    # each folder alone is one zone (the src.retrieve path: load_folder twice, then to_local)
    _write(tmp_path / "db", pair[0])
    _write(tmp_path / "q", pair[1])
    db, q = load_folder(tmp_path / "db", what="database"), load_folder(tmp_path / "q", what="queries")
    where = rf"{re.escape(str(tmp_path / 'db'))} \(database\) and {re.escape(str(tmp_path / 'q'))} \(queries\)"
    with pytest.raises(DataError, match=rf"^{where}: @UTM names span UTM zones {zones}"):
        to_local(db, q)


def test_to_local_one_zone_unchanged(tmp_path):
    _write(tmp_path / "db", ONE_ZONE[0])
    _write(tmp_path / "q", ONE_ZONE[1])
    db, q = load_folder(tmp_path / "db", what="database"), load_folder(tmp_path / "q", what="queries")
    assert to_local(db, q) is None
    np.testing.assert_array_equal(db.xy, [[585380.92, 4477283.54]])
    np.testing.assert_array_equal(q.xy, [[585390.92, 4477290.54]])
    assert q.notes == []
