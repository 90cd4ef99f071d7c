"""Review 8, the recorded walk (``python -m src.localize recording=IMU photos=DIR database=DIR``) with the files
users bring:

* a 9-axis IMU CSV (time, acc, gyr, mag columns) was read as accelerometer-only, without a word: the walk
  headed due east whatever the walker did. Its header names now give the column map (in ``src.pdr`` too:
  one reader), ``recorded.csv_layout`` maps a file without such names, and a recording without a gyroscope
  or magnetometer is one line (absolute headings need both);
* a CSV in milliseconds was refused with the hint ``pass time_unit='ms'``, which the walk could not follow:
  ``recorded.time_unit`` exists, and the hint names it;
* ``recorded.truth`` in cp1252 was a UnicodeDecodeError traceback: one line, as the other CSVs;
* an empty photo was blamed on a missing EXIF date: it is said to be unreadable;
* the database frame of a latitude/longitude database (first geotagged image by name) could not be set and
  was written nowhere: ``recorded.origin_wgs84`` sets it, ``recorded.json`` records it.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from src.utils.errors import DataError
from tests.pdr.synthetic_walk import synthetic_walk

HEAD = "time_s,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"


def _walk_csv(path: Path, header: str | None = HEAD, time_scale: float = 1.0, sensors: int = 3,
              duration_s: float = 20.0) -> Path:
    """A synthetic walk due north (heading pi/2 CCW from east, no declination) as a sensor CSV."""
    rec = synthetic_walk(duration_s=duration_s, fs=100.0, psi0=np.pi / 2)
    cols = [rec.t * time_scale, rec.acc, rec.gyr, rec.mag][:1 + sensors]
    arr = np.column_stack(cols)
    lines = ([header] if header else []) + [",".join(f"{v:.9g}" for v in row) for row in arr]
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------------------ the reader (src.pdr's too)
def test_nine_axis_csv_reads_gyro_and_magnetometer_by_header_names(tmp_path):
    from src.imu.loader import load_recording
    from src.pdr import PDRConfig, run_pdr

    truth = synthetic_walk(duration_s=20.0, fs=100.0, psi0=np.pi / 2)
    rec = load_recording(_walk_csv(tmp_path / "walk.csv"))
    assert rec.gyr is not None and rec.mag is not None        # before: both None, nothing said
    np.testing.assert_allclose(rec.mag, truth.mag, atol=1e-5)
    np.testing.assert_allclose(rec.gyr, truth.gyr, atol=1e-7)
    res = run_pdr(rec, PDRConfig())
    assert res.heading_mode == "absolute"
    assert res.xy[-1, 1] > 0.9 * res.distance and abs(res.xy[-1, 0]) < 0.1 * res.distance   # north, not east
    # any order, other spellings (gx / gyro_x / Magnetometer_X), a canonical unit in parentheses
    other = "timestamp,mx,my,mz,accel_x,accel_y,accel_z,gyro_x (rad/s),gyro_y (rad/s),gyro_z (rad/s)"
    p = tmp_path / "other.csv"
    body = np.column_stack([truth.t, truth.mag, truth.acc, truth.gyr])
    p.write_text(other + "\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in body) + "\n")
    rec2 = load_recording(p)
    np.testing.assert_allclose(rec2.acc, rec.acc, atol=1e-6)
    np.testing.assert_allclose(rec2.mag, rec.mag, atol=1e-6)
    # a header naming a unit converts it (gyro in deg/s)
    deg = tmp_path / "deg.csv"
    body = np.column_stack([truth.t, truth.acc, np.degrees(truth.gyr)])
    deg.write_text("t,ax,ay,az,gx (deg/s),gy (deg/s),gz (deg/s)\n"
                   + "\n".join(",".join(f"{v:.9g}" for v in r) for r in body) + "\n")
    np.testing.assert_allclose(load_recording(deg).gyr, rec.gyr, atol=1e-6)


def test_csv_column_map_and_incomplete_names(tmp_path):
    from src.imu.loader import load_recording

    bare = _walk_csv(tmp_path / "bare.csv", header=None)
    assert load_recording(bare).mag is None                  # no names: time + accelerometer, as documented
    rec = load_recording(bare, layout={"t": 0, "acc": [1, 2, 3], "gyr": [4, 5, 6], "mag": [7, 8, 9]})
    assert rec.gyr is not None and rec.mag is not None
    with pytest.raises(DataError, match=r"bare\.csv: CSV layout: unknown field 'gyro'"):
        load_recording(bare, layout={"gyro": [4, 5, 6]})
    with pytest.raises(DataError, match=r"bare\.csv: CSV layout: mag=\[7, 8\] is not three columns"):
        load_recording(bare, layout={"mag": [7, 8]})
    part = _walk_csv(tmp_path / "part.csv", header="t,acc_x,acc_y,acc_z,gyr_x,gyr_y,w,mag_x,mag_y,mag_z")
    with pytest.raises(DataError, match=r"part\.csv: header names gyr columns 'gyr_x', 'gyr_y' but not all of x, y, z"
                       ) as ei:
        load_recording(part)
    assert "\n" not in str(ei.value)


def test_millisecond_hint_names_the_walks_option(tmp_path):
    from src.imu.loader import load_recording

    ms = _walk_csv(tmp_path / "ms.csv", header="t_ms,ax,ay,az,gx,gy,gz,mx,my,mz", time_scale=1000.0)
    with pytest.raises(DataError, match=r"pass time_unit='ms': time_unit=ms in src\.pdr, recorded\.time_unit=ms in "
                                        r"src\.localize"):
        load_recording(ms)
    assert load_recording(ms, time_unit="ms").mag is not None


# ------------------------------------------------------------------------------ the walk's checks (before any work)
def _localize(cfg, recording, database="no_db", photos="no_photos", pdr=None, output=None):
    from src.fusion.kalman import FusionConfig
    from src.localization.recorded import localize_recorded

    return localize_recorded(recording, photos, database, _model(), cfg, FusionConfig(), pdr or {}, None, output,
                             plots=False, progress=False)


def test_recorded_walk_refuses_a_recording_without_gyro_and_magnetometer(tmp_path):
    """An accelerometer-only recording: one line naming it and recorded.csv_layout (before: a track due east)."""
    from src.localization.recorded import RecordedConfig

    acc_only = _walk_csv(tmp_path / "acc.csv", header="t,ax,ay,az", sensors=1)
    cfg = RecordedConfig(start_xy=[0.0, 0.0])
    with pytest.raises(DataError, match=r"acc\.csv: the recording has no gyroscope and no magnetometer; a CSV's "
                                        r"sensor columns .* recorded\.csv_layout=\{t: 0, .*pdr\.heading_mode=initial"
                       ) as ei:
        _localize(cfg, acc_only)
    assert "\n" not in str(ei.value)
    # heading_mode=initial is the user's choice: the walk goes on (to the missing database here)
    with pytest.raises(DataError, match=r"no_db"):
        _localize(cfg, acc_only, pdr={"heading_mode": "initial"})


def test_recorded_settings_exist_and_are_checked(tmp_path):
    from src.localization.recorded import RecordedConfig

    cfg = RecordedConfig.from_cfg({"time_unit": "ms", "csv_layout": {"t": 0, "acc": [1, 2, 3]},
                                   "origin_wgs84": [49.0, 11.0]})
    assert cfg.time_unit == "ms" and cfg.origin_wgs84 == [49.0, 11.0]
    walk = _walk_csv(tmp_path / "walk.csv")
    with pytest.raises(DataError, match=r"recorded\.origin_wgs84=\[95\.0, 11\.0\]: expected \[lat, lon\]"):
        _localize(RecordedConfig(start_xy=[0, 0], origin_wgs84=[95.0, 11.0]), walk)   # before the recording is read


def test_recorded_truth_not_utf8_is_one_line(tmp_path):
    from src.localization.recorded import _read_truth

    p = tmp_path / "truth_cp1252.csv"
    p.write_bytes("t,east,north,note\n1,0,0,T\u00fcr 3\n2,1,0,\n".encode("cp1252"))
    with pytest.raises(DataError, match=r"truth_cp1252\.csv: not UTF-8 text \(byte 0xfc at offset 25\); save it as "
                                        r"UTF-8") as ei:
        _read_truth(str(p))
    assert "\n" not in str(ei.value)
    p.write_text("t,east,north,note\n1,0,0,T\u00fcr 3\n\n2,x,0,\n", encoding="utf-8")
    with pytest.raises(DataError, match=r"line 4: not three numbers"):   # line numbers as before
        _read_truth(str(p))


def test_empty_photo_is_unreadable_not_undated(tmp_path):
    from src.localization.recorded import RecordedConfig, photo_times

    good, empty, plain = tmp_path / "a.jpg", tmp_path / "b.jpg", tmp_path / "c.jpg"
    exif = Image.Exif()
    exif.get_ifd(0x8769)[36867] = "2024:05:01 10:00:05"
    Image.new("RGB", (8, 8)).save(good, exif=exif)
    empty.write_bytes(b"")
    Image.new("RGB", (8, 8)).save(plain)
    cfg = RecordedConfig(recording_start="2024-05-01T10:00:00")
    with pytest.raises(DataError, match=r"b\.jpg: corrupt or unreadable image"):
        photo_times(["a.jpg", "b.jpg"], [str(good), str(empty)], cfg)
    with pytest.raises(DataError, match=r"c\.jpg: photo has no EXIF DateTimeOriginal"):   # a readable one: the advice
        photo_times(["a.jpg", "c.jpg"], [str(good), str(plain)], cfg)


# ------------------------------------------------------------------------------ end to end: frame and headings
def _model():
    import torch

    from src.models.place_model import build_place_model
    from tests._own_data import AGGREGATOR, BACKBONE

    torch.manual_seed(0)
    return build_place_model(BACKBONE, AGGREGATOR).eval()


def _folders(tmp_path: Path, lat_lon: bool = True) -> tuple[Path, Path]:
    """A database of 6 images along a street due north (a ``name,lat,lon`` or ``name,east,north`` CSV) and 3
    photos with a ``name,t`` CSV beside them."""
    rng = np.random.default_rng(0)
    db, ph = tmp_path / "db", tmp_path / "photos"
    db.mkdir()
    ph.mkdir()
    rows = []
    for i in range(6):
        Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(db / f"d{i}.png")
        north = 4.0 * i
        rows.append(f"d{i}.png,{49.46 + north / 111_200:.9f},11.06" if lat_lon else f"d{i}.png,0,{north}")
    (db / "pos.csv").write_text(("name,lat,lon\n" if lat_lon else "name,east,north\n") + "\n".join(rows) + "\n")
    for j in range(3):
        Image.fromarray(rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)).save(ph / f"p{j}.png")
    (ph / "times.csv").write_text("name,t\np0.png,5\np1.png,10\np2.png,15\n")
    return db, ph


def test_recorded_walk_end_to_end_heads_north_and_records_its_frame(tmp_path):
    from src.localization.recorded import RecordedConfig

    db, ph = _folders(tmp_path)
    walk = _walk_csv(tmp_path / "walk_ms.csv", header="t_ms," + HEAD.split(",", 1)[1], time_scale=1000.0)
    base = dict(photo_times=str(ph / "times.csv"), start_xy=[0.0, 0.0], image_size=[24, 32],
                cache_dir=str(tmp_path / "cache"))
    cfg = RecordedConfig.from_cfg({**base, "time_unit": "ms"})
    rep = _localize(cfg, walk, db, ph, output=tmp_path / "out")
    xy = np.asarray(rep["trajectories"]["MDR-PDR"]["xy"])
    dist = rep["methods"]["MDR-PDR"]["distance_m"]
    assert xy[-1, 1] > 0.9 * dist and abs(xy[-1, 0]) < 0.1 * dist            # north (before: due east)
    saved = json.loads((tmp_path / "out" / "recorded.json").read_text())
    assert saved["origin_wgs84"] == pytest.approx([49.46, 11.06])             # the first image, by name
    assert "around 49.4600000, 11.0600000 (the first geotagged database image d0.png" in saved["frame"]
    top = {c["name"]: c["position"] for p in saved["photos_detail"] for c in p["top5"]}
    assert top["d2.png"] == pytest.approx([0.0, 8.0], abs=0.01)
    # the origin given: the frame moves with it, and says so
    origin = [49.46 + 8.0 / 111_200, 11.06]
    rep = _localize(RecordedConfig.from_cfg({**base, "time_unit": "ms", "origin_wgs84": origin}), walk, db, ph)
    assert rep["origin_wgs84"] == pytest.approx(origin) and "(recorded.origin_wgs84)" in rep["frame"]
    top = {c["name"]: c["position"] for p in rep["photos_detail"] for c in p["top5"]}
    assert top["d2.png"] == pytest.approx([0.0, 0.0], abs=0.01)


def test_recorded_walk_metric_database_frame_and_origin(tmp_path):
    from src.localization.recorded import RecordedConfig

    db, ph = _folders(tmp_path, lat_lon=False)
    walk = _walk_csv(tmp_path / "walk.csv", duration_s=18.0)
    base = dict(photo_times=str(ph / "times.csv"), start_xy=[0.0, 0.0], image_size=[24, 32],
                cache_dir=str(tmp_path / "cache"))
    rep = _localize(RecordedConfig(**base), walk, db, ph)
    assert rep["origin_wgs84"] is None and rep["frame"] == "the database's own metres (east/north as given)"
    with pytest.raises(DataError, match=r"recorded\.origin_wgs84=\[49\.0, 11\.0\] sets the frame of latitude/longitude "
                                        r"positions, but the database's are metres"):
        _localize(RecordedConfig(**base, origin_wgs84=[49.0, 11.0]), walk, db, ph)
