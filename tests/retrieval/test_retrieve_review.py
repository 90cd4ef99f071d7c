"""Review fixes of ``src.retrieve`` and the Tokyo NMS depth: options checked before any work, a
times CSV beside the query photos, phone photos (EXIF lat/lon) against an ``@UTM`` database, NMS
over panoramas of more than 12 images."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from src.data import tokyo as tokyo_data
from src.data.sources import PlaceSource
from src.retrieval import tokyo
from src.retrieval.evaluation import evaluate_descriptors
from src.retrieval.folder_search import retrieve_folders
from src.retrieve import retrieve, validate_retrieve
from src.utils.errors import DataError
from tests.conftest import compose_cfg


class _Mean(torch.nn.Module):
    """A descriptor model of no training: the normalised mean colour."""

    def forward(self, x):
        return torch.nn.functional.normalize(x.mean((2, 3)), dim=1)


def _img(path, colour):
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", (32, 24), colour).save(path)


# --- (4) options -----------------------------------------------------------------------------------

@pytest.mark.parametrize("opt, msg", [
    ("pos_thr=-25", r"pos_thr=-25: expected a finite number > 0"),
    ("pos_thr=0", r"pos_thr=0: expected a finite number > 0"),
    ("pos_thr=nan", r"pos_thr=nan: expected a finite number"),
    ("recall_ns=[0,1]", r"recall_ns=\[0, 1\]: expected a non-empty list of integers >= 1"),
    ("image_size=[120]", r"image_size=\[120\]: expected \[H, W\]"),
    ("image_size=[0,0]", r"image_size=\[0, 0\]: expected \[H, W\] with both sides at least"),
    ("batch_size=0", r"batch_size=0: expected an integer >= 1"),
    ("k=0", r"k=0: expected an integer >= 1"),
    ("origin_wgs84=[35.66]", r"origin_wgs84=\[35.66\]: expected \[lat, lon\]"),
    ("origin_wgs84=[95,0]", r"origin_wgs84=\[95, 0\]: expected \[lat, lon\]"),
    ("origin_wgs84=[nan,0]", r"origin_wgs84=\[nan, 0\]: expected \[lat, lon\]"),
    ("index=flat", r"index='flat': expected one of exact, ivf, hnsw, auto"),
])
def test_bad_options_are_one_line_before_any_work(tmp_path, opt, msg):
    # nothing exists: the option is named before the folders, the checkpoint or the output are looked at
    cfg = compose_cfg("retrieve", ["database=nowhere_db", "queries=nowhere_q", "ckpt_path=nowhere.ckpt", opt],
                      tmp_path)
    with pytest.raises(DataError, match=msg) as e:
        retrieve(cfg)
    assert "\n" not in str(e.value)
    assert not (tmp_path / "out").exists()


def test_shipped_options_pass(tmp_path):
    cfg = compose_cfg("retrieve", ["database=d", "queries=q", "ckpt_path=c", "origin_wgs84=[35.66,139.7]",
                                   "image_size=null"], tmp_path)
    validate_retrieve(cfg)
    validate_retrieve(compose_cfg("retrieve", ["database=d", "queries=q"], tmp_path))


# --- (1) and (7) through retrieve_folders ----------------------------------------------------------

def _db(tmp_path):
    for i, c in enumerate([(255, 0, 0), (0, 255, 0)]):
        _img(tmp_path / "db" / f"@{100 * i}.0@0.0@17@T@@@@@@@@@@@.jpg", c)
    return tmp_path / "db"


def test_times_csv_beside_the_photos_does_not_block_retrieval(tmp_path):
    for i, c in enumerate([(255, 0, 0), (0, 255, 0)]):
        _img(tmp_path / "photos" / f"IMG_{i}.jpg", c)
    (tmp_path / "photos" / "photo_times.csv").write_text("name,t\nIMG_0.jpg,12.5\nIMG_1.jpg,40.0\n")
    logs = []
    rep = retrieve_folders(_Mean(), _db(tmp_path), tmp_path / "photos", k=2, output_dir=tmp_path / "out",
                           image_size=None, grids=False, progress=False, log=logs.append)
    assert rep["recall"] is None and rep["num_queries"] == 2
    assert [r["top"][0]["name"] for r in rep["results"]] == ["@0.0@0.0@17@T@@@@@@@@@@@.jpg",
                                                             "@100.0@0.0@17@T@@@@@@@@@@@.jpg"]
    assert any(line.startswith("note: queries: skipped photo_times.csv")
               for entry in logs for line in entry.splitlines())
    rep = retrieve_folders(_Mean(), tmp_path / "db", tmp_path / "photos", k=2, output_dir=tmp_path / "out",
                           image_size=None, grids=False, progress=False, queries_csv="none", log=lambda s: None)
    assert rep["num_queries"] == 2 and not rep["query_folder"].notes


def test_gps_phone_photos_against_utm_names_are_searched_unscored(tmp_path):
    from PIL import ExifTags
    from PIL.TiffImagePlugin import IFDRational

    q = tmp_path / "q" / "00010.jpg"
    q.parent.mkdir()
    exif = Image.Exif()
    g = exif.get_ifd(ExifTags.IFD.GPSInfo)
    g[1], g[2], g[3], g[4] = "N", (IFDRational(35, 1), IFDRational(39, 1), IFDRational(3, 1)), \
        "E", (IFDRational(139, 1), IFDRational(41, 1), IFDRational(54, 1))
    Image.new("RGB", (32, 24), (0, 250, 0)).save(q, exif=exif)
    logs = []
    rep = retrieve_folders(_Mean(), _db(tmp_path), tmp_path / "q", k=2, output_dir=tmp_path / "out",
                           image_size=None, grids=False, progress=False, log=logs.append)
    assert rep["recall"] is None and rep["num_queries_with_position"] == 0
    assert rep["results"][0]["top"][0]["name"].startswith("@100.0@")
    notes = [line for entry in logs for line in entry.splitlines() if line.startswith("note: queries:")]
    assert len(notes) == 1 and "latitude/longitude but the database's are metres" in notes[0]


# --- (5) NMS depth over panoramas of more than 12 images -------------------------------------------

def test_search_depth_covers_the_largest_panorama():
    assert tokyo.search_depth(25, None) == 25
    assert tokyo.search_depth(25, np.repeat([0, 1, 2], 12)) == 300
    assert tokyo.search_depth(3, np.repeat([0, 1, 2], 24)) == 72
    assert tokyo.search_depth(3, np.repeat([7, 9], [5, 30])) == 90


def test_nms_fills_k_panoramas_of_24_cutouts():
    per, n_pano = 24, 5
    utm = np.repeat([[1000.0 * i, 0.0] for i in range(n_pano)], per, 0)
    names = [f"{i:03d}/{i:06d}_pitch{p}_yaw{y}.jpg" for i in range(n_pano) for p in (1, 2) for y in range(1, 13)]
    pano = tokyo_data.panorama_ids(names, utm)                 # no _PPP_YYY tail: grouped by position
    assert np.bincount(pano).tolist() == [per] * n_pano
    src = PlaceSource("t", names, ["q.jpg"], utm, [[4000.0, 0.0]], db_panorama=pano)
    db = np.zeros((len(names), 2), np.float32)
    db[:, 0] = pano
    db[pano == 4, 0] = 1.6                                     # the right place ranks third of the panoramas
    r = evaluate_descriptors(np.array([[0.5, 0]], np.float32), db, src, ns=(1, 2, 3))
    assert r["recall"] == {"R@1": 0.0, "R@2": 0.0, "R@3": 100.0}
    assert (r["predictions"] >= 0).all()


@pytest.mark.parametrize("kw,msg", [({"pos_thr": -25}, "pos_thr must be a finite distance > 0"),
                                    ({"pos_thr": float("nan")}, "pos_thr must be"), ({"pos_thr": 0}, "pos_thr must be"),
                                    ({"recall_ns": [0, 1]}, "recall_ns must be whole numbers >= 1")])
def test_the_python_api_checks_its_options_too(kw, msg, tmp_path):
    """retrieve_folders called directly: pos_thr=-25 scored every query right (the radius is squared)."""
    from src.retrieval.folder_search import retrieve_folders

    with pytest.raises(DataError, match=msg):
        retrieve_folders(torch.nn.Identity(), tmp_path / "db", tmp_path / "q", output_dir=tmp_path / "out", **kw)
