"""Review 8: latitude/longitude positions of a user's own folders.

* an EXIF GPS block without a fix (``GPSStatus`` V, or exactly 0N 0E, as cameras write before a fix) is
  no position -- it was read as 0N 0E, became the origin and distorted every distance;
* a given ``origin_wgs84`` far from every image (``[lon, lat]`` swapped) is one error line naming it --
  it was used as the tangent point of the local plane, which foreshortened the distances.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import ExifTags, Image

from src.data.folders import MAX_ORIGIN_DISTANCE_M, exif_gps, load_folder, to_local
from src.utils.errors import DataError
from src.utils.geo import great_circle_m
from tests.data.test_folders_review import gps_dms

M_PER_DEG_LAT = 111_132.0     # at ~45 deg (within 0.1 %)


def _gps_img(path: Path, lat: float, lon: float, status: str | None = None, value: int = 128) -> Path:
    """A JPEG with an EXIF GPS block (degrees, minutes, seconds), optionally with GPSStatus (tag 9)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    exif = Image.Exif()
    g = exif.get_ifd(ExifTags.IFD.GPSInfo)
    g[1], g[2], g[3], g[4] = ("N" if lat >= 0 else "S"), gps_dms(lat), ("E" if lon >= 0 else "W"), gps_dms(lon)
    if status is not None:
        g[9] = status
    Image.fromarray(np.full((12, 16, 3), value, np.uint8)).save(path, exif=exif)
    return path


# --- EXIF GPS without a fix ----------------------------------------------------------------------------

@pytest.mark.parametrize("lat, lon, status", [(0.0, 0.0, "V"), (43.6, 1.39, "V"), (0.0, 0.0, "A"), (0.0, 0.0, None)])
def test_exif_gps_without_a_fix_is_no_position(tmp_path, lat, lon, status):
    assert exif_gps(_gps_img(tmp_path / "void.jpg", lat, lon, status)) is None


@pytest.mark.parametrize("status", ["A", None])
def test_exif_gps_with_a_fix_is_read(tmp_path, status):
    lat, lon = exif_gps(_gps_img(tmp_path / "a.jpg", 43.565, 1.3925, status))
    assert lat == pytest.approx(43.565, abs=1e-6) and lon == pytest.approx(1.3925, abs=1e-6)
    # one coordinate 0 is a real place (on the equator / the prime meridian), not a missing fix
    assert exif_gps(_gps_img(tmp_path / "eq.jpg", 0.0, 9.5, status)) == pytest.approx((0.0, 9.5), abs=1e-6)


def test_void_first_image_is_kept_without_a_position_and_counted(tmp_path):
    # the reviewer's case: IMG_0000 taken before the fix sorts first; three real images 100 m apart, due north
    _gps_img(tmp_path / "IMG_0000.JPG", 0.0, 0.0, "V", value=10)
    for i in range(1, 4):
        _gps_img(tmp_path / f"IMG_{i:04d}.JPG", 43.565 + i * 100 / M_PER_DEG_LAT, 1.3925, "A", value=10 + 40 * i)
    db = load_folder(tmp_path, what="database")
    assert db.source == ["", "exif", "exif", "exif"] and db.void_gps == 1
    origin = to_local(db)
    assert origin == pytest.approx((43.565 + 100 / M_PER_DEG_LAT, 1.3925), abs=1e-6)   # the first real image
    assert np.isnan(db.xy[0]).all()
    np.testing.assert_allclose(np.linalg.norm(np.diff(db.xy[1:], axis=0), axis=1), [100, 100], atol=0.5)
    line = db.summary("database").splitlines()[0]
    assert "3 with a position (3 from exif); 1 without a position" in line
    assert "1 of them with an EXIF GPS block that has no fix (GPSStatus V or 0N 0E)" in line


# --- a far origin_wgs84 --------------------------------------------------------------------------------

def _ll_folder(root: Path, lat0: float = 49.4613, lon0: float = 11.111) -> Path:
    """Two images ~30 m apart east-west, positions as a name,lat,lon CSV."""
    root.mkdir(parents=True, exist_ok=True)
    for name, v in (("a.png", 40), ("b.png", 200)):
        Image.fromarray(np.full((12, 16, 3), v, np.uint8)).save(root / name)
    dlon = 30.0 / (111_320.0 * float(np.cos(np.radians(lat0))))
    (root / "pos.csv").write_text(f"name,lat,lon\na.png,{lat0},{lon0}\nb.png,{lat0},{lon0 + dlon!r}\n")
    return root


def test_swapped_origin_is_one_line_naming_it(tmp_path):
    db = load_folder(_ll_folder(tmp_path / "db"))
    with pytest.raises(DataError) as e:
        to_local(db, origin_wgs84=[11.111, 49.4613])          # [lon, lat]: ~5500 km away
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("origin_wgs84=[11.111, 49.4613] is 5,527.8 km from the nearest image")
    assert "(is it [lon, lat]?)" in msg


def test_origin_near_the_images_is_used(tmp_path):
    db = load_folder(_ll_folder(tmp_path / "db"))
    dist = []
    for origin in (None, [49.4613, 11.111], [49.4613 + 0.85, 11.111]):   # the default, 8 m and 95 km off
        to_local(db, origin_wgs84=origin)
        dist.append(np.linalg.norm(db.xy[1] - db.xy[0]))
    assert dist[0] == pytest.approx(30.0, abs=0.1)        # 30 m on the sphere; ~30.06 m on the ellipsoid
    np.testing.assert_allclose(dist, dist[0], atol=0.005)  # the plane's scale error at 100 km: ~(d/R)^2/2


def test_origin_bound_is_measured_from_the_nearest_image_of_either_folder(tmp_path):
    lim_deg = MAX_ORIGIN_DISTANCE_M / M_PER_DEG_LAT
    db = load_folder(_ll_folder(tmp_path / "db"))
    q = load_folder(_ll_folder(tmp_path / "q", lat0=49.4613 + 1.5 * lim_deg))   # queries 150 km north
    assert to_local(db, q, [49.4613 - 0.9 * lim_deg, 11.111]) is not None        # 90 km south of the database
    assert to_local(db, q, [49.4613 + 2.4 * lim_deg, 11.111]) is not None        # 90 km north of the queries
    with pytest.raises(DataError, match=r"^origin_wgs84=.* is 11\d\.\d km from the nearest image"):
        to_local(db, q, [49.4613 - 1.1 * lim_deg, 11.111])


def test_great_circle_m():
    assert great_circle_m(49.0, 11.0, 50.0, 11.0) == pytest.approx(111_195, rel=1e-4)   # 1 deg on the sphere
    assert great_circle_m(0.0, 179.9999, 0.0, -179.9999) == pytest.approx(22.24, abs=0.01)
    np.testing.assert_allclose(great_circle_m([10.0, 10.0], [20.0, 20.0], 10.0, 20.0), [0.0, 0.0], atol=1e-9)
