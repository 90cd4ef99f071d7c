"""Review 8: the positions ``src.retrieve`` writes.

* ``retrieval.csv`` wrote them with ``%.6g`` -- a UTM northing to 10 m, lat/lon to 4 decimals (~10 m); now
  metres to the millimetre and lat/lon with every digit, as ``retrieval.json`` has them;
* lat/lon were converted back from the local plane at height 0 (1.5 m off at 50 km from the origin, ~100 m
  at 200 km); now each database image's own lat/lon, as read;
* an ``origin_wgs84`` given as ``[lon, lat]`` is one error line before any work (it was used silently).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from PIL import Image

from src.retrieval.folder_search import retrieve_folders
from src.utils.errors import DataError
from tests.retrieval.test_retrieve_index import ScaledColour

COLOURS = [(200, 0, 0), (0, 200, 0), (0, 0, 200), (200, 200, 0)]


def _images(folder: Path, names: list[str]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for n, c in zip(names, COLOURS):
        Image.new("RGB", (16, 12), c).save(folder / n)


def _retrieve(tmp_path: Path, db: Path, q: Path, **kw) -> tuple[list[dict], dict]:
    out = tmp_path / "out"
    retrieve_folders(ScaledColour(), db, q, k=4, output_dir=out, image_size=(12, 16), progress=False, grids=False,
                     recall_ns=(1,), cache_dir=tmp_path / "cache", log=lambda s: None, **kw)
    rows = list(csv.DictReader((out / "retrieval.csv").open(newline="")))
    return rows, json.loads((out / "retrieval.json").read_text())


def test_utm_positions_keep_their_millimetres(tmp_path):
    utm = [(585380.92, 4477283.54), (585390.92, 4477290.54), (585401.005, 4477297.125)]
    names = [f"@{e}@{n}@17@T@@.png" for e, n in utm]
    _images(tmp_path / "db", names)
    _images(tmp_path / "q", ["q.png"])
    (tmp_path / "q" / "pos.csv").write_text("name,east,north\nq.png,585381,4477284\n")
    rows, rep = _retrieve(tmp_path, tmp_path / "db", tmp_path / "q")
    assert len(rows) == 3 and "lat" not in rows[0]
    by_name = {r["name"]: r for r in rows}
    for name, (e, n) in zip(names, utm):
        assert (by_name[name]["east"], by_name[name]["north"]) == (f"{e:.3f}", f"{n:.3f}")   # was 585381, 4.47728e+06
    for item in rep["results"][0]["top"]:                   # the CSV says what the JSON says (to 0.5 mm)
        r = by_name[item["name"]]
        assert float(r["east"]) == pytest.approx(item["position"][0], abs=5e-4)
        assert float(r["north"]) == pytest.approx(item["position"][1], abs=5e-4)


def test_lat_lon_are_each_images_own_every_digit(tmp_path):
    # 0, 50 and 200 km north of the first image (the default origin), plus one image without a position
    lls = {"a.png": (49.4613, 11.111), "b.png": (49.9113, 11.111), "c.png": (51.2613, 11.111),
           "t.png": (35.681236, 139.767125)}
    _images(tmp_path / "db", ["a.png", "b.png", "c.png", "z.png"])
    (tmp_path / "db" / "pos.csv").write_text("name,lat,lon\n" + "".join(
        f"{n},{la},{lo}\n" for n, (la, lo) in list(lls.items())[:3]))
    _images(tmp_path / "q", ["q.png"])
    (tmp_path / "q" / "pos.csv").write_text("name,lat,lon\nq.png,49.46131,11.11101\n")
    rows, rep = _retrieve(tmp_path, tmp_path / "db", tmp_path / "q")
    by_name = {r["name"]: r for r in rows}
    top = {item["name"]: item for item in rep["results"][0]["top"]}
    for n in ("a.png", "b.png", "c.png"):
        assert tuple(top[n]["lat_lon"]) == lls[n]                                   # c.png was 98.7 m south
        assert (by_name[n]["lat"], by_name[n]["lon"]) == (repr(lls[n][0]), repr(lls[n][1]))   # was 51.2604, 11.111
    assert "lat_lon" not in top["z.png"] and (by_name["z.png"]["lat"], by_name["z.png"]["lon"]) == ("", "")
    assert by_name["a.png"]["east"] == by_name["a.png"]["north"] == "0.000"         # the origin, no "-0.000"
    assert float(by_name["c.png"]["north"]) == pytest.approx(top["c.png"]["position"][1], abs=5e-4)


def test_lat_lon_in_the_csv_keep_their_digits_near_the_origin(tmp_path):
    # Tokyo: two images 55 m apart were written 35.6812,139.767 / 35.6816,139.768 (40 m N, 90 m E apart)
    _images(tmp_path / "db", ["a.png", "b.png"])
    (tmp_path / "db" / "pos.csv").write_text("name,lat,lon\na.png,35.681236,139.767125\nb.png,35.6816,139.76754\n")
    _images(tmp_path / "q", ["q.png"])
    rows, rep = _retrieve(tmp_path, tmp_path / "db", tmp_path / "q", queries_csv="none")
    got = {r["name"]: (float(r["lat"]), float(r["lon"])) for r in rows}
    assert got == {"a.png": (35.681236, 139.767125), "b.png": (35.6816, 139.76754)}
    assert {i["name"]: tuple(i["lat_lon"]) for i in rep["results"][0]["top"]} == got


def test_swapped_origin_is_refused_before_any_work(tmp_path):
    _images(tmp_path / "db", ["a.png", "b.png"])
    (tmp_path / "db" / "pos.csv").write_text("name,lat,lon\na.png,49.4613,11.111\nb.png,49.4613,11.1114\n")
    _images(tmp_path / "q", ["q.png"])
    with pytest.raises(DataError, match=r"^origin_wgs84=\[11.111, 49.4613\] is 5,527.8 km from the nearest image "
                                        r"position \(49.461300, 11.111400\); expected \[lat, lon\] within 100 km"):
        _retrieve(tmp_path, tmp_path / "db", tmp_path / "q", origin_wgs84=[11.111, 49.4613])
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()
    rows, rep = _retrieve(tmp_path, tmp_path / "db", tmp_path / "q", origin_wgs84=[49.4613, 11.111])
    assert rep["origin_wgs84"] == [49.4613, 11.111] and len(rows) == 2
