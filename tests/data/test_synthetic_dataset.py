"""Dataset writer of the synthetic city: Pitts30k .mat layout, images, splits, Places365 lists."""
from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from src.data.dbstruct import FIELDS_10, load_dbstruct
from src.data.synthetic import CONDITION_PATTERN, UTM_OFFSET, load_city, prepare, preset_config, read_manifest

SPLITS = ("train", "val", "test")


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory) -> Path:
    return prepare(tmp_path_factory.mktemp("syn") / "tiny", preset="tiny", seed=0, progress=False)


def _mat(root: Path, split: str) -> Path:
    return root / "datasets" / f"synthetic_{split}.mat"


def test_mat_field_layout_matches_pitts30k(tiny_root):
    for split in SPLITS:
        raw = scipy.io.loadmat(str(_mat(tiny_root, split)))
        s = raw["dbStruct"]
        assert s.dtype.names == FIELDS_10
        f = s.item()
        assert str(f[0].ravel()[0]) == split
        n, m = f[1].shape[0], f[3].shape[0]
        assert n > 0 and m > 0
        assert f[2].shape == (2, n) and f[4].shape == (2, m)
        assert int(f[5].ravel()[0]) == n and int(f[6].ravel()[0]) == m
        assert float(f[7].ravel()[0]) == 25.0
        assert float(f[8].ravel()[0]) == 625.0
        assert float(f[9].ravel()[0]) == 100.0
        # UTM-like values: local metres + the documented offset
        assert np.all(f[2][0] > UTM_OFFSET[0] - 1000) and np.all(f[2][1] > UTM_OFFSET[1] - 1000)
        assert raw["__header__"].startswith(b"MATLAB 5.0 MAT-file")


def test_dbstruct_reads_back_and_images_decode(tiny_root):
    cfg = read_manifest(tiny_root)["config"]
    hw = (cfg["image_height"], cfg["image_width"])
    for split in SPLITS:
        db = load_dbstruct(_mat(tiny_root, split))
        assert db.which_set == split
        assert db.num_images == len(db.utm_db) and db.num_queries == len(db.utm_q)
        assert db.num_images % cfg["db_yaws"] == 0
        for name in db.db_image_fns:
            assert re.fullmatch(rf"database/{split}/\d{{3}}/\d{{6}}_yaw\d{{2}}\.jpg", name)
            img = cv2.imread(str(tiny_root / name))
            assert img is not None and img.shape == (*hw, 3), name
        for name in db.q_image_fns:
            assert re.search(CONDITION_PATTERN, name), name
            assert name.startswith(f"{split}/")
            img = cv2.imread(str(tiny_root / "queries_real" / name))
            assert img is not None and img.shape == (*hw, 3), name
        # the 12 cutouts of a place share its position
        places = db.utm_db.reshape(-1, cfg["db_yaws"], 2)
        assert np.allclose(places, places[:, :1])


def test_queries_are_off_the_database_points_and_mix_conditions(tiny_root):
    cfg = read_manifest(tiny_root)["config"]
    seen = set()
    for split in SPLITS:
        db = load_dbstruct(_mat(tiny_root, split))
        d = np.sqrt(((db.utm_q[:, None] - db.utm_db[None]) ** 2).sum(-1)).min(1)
        assert np.all(d >= cfg["query_offset_min"] - 1e-6) and np.all(d <= cfg["query_offset_max"] + 1e-6)
        conds = [re.search(CONDITION_PATTERN, n).group(1) for n in db.q_image_fns]
        seen |= set(conds)
        counts = {c: conds.count(c) for c in ("day", "sunset", "night")}
        assert max(counts.values()) - min(counts.values()) <= 1      # ~1/3 each
    assert seen == {"day", "sunset", "night"}


def test_night_queries_are_darker(tiny_root):
    db = load_dbstruct(_mat(tiny_root, "train"))
    mean = {"day": [], "night": []}
    for n in db.q_image_fns:
        c = re.search(CONDITION_PATTERN, n).group(1)
        if c in mean:
            mean[c].append(cv2.imread(str(tiny_root / "queries_real" / n)).mean())
    assert np.mean(mean["night"]) < 0.5 * np.mean(mean["day"])


def test_splits_come_from_disjoint_districts(tiny_root):
    pos = {}
    for split in SPLITS:
        db = load_dbstruct(_mat(tiny_root, split))
        pos[split] = np.concatenate([db.utm_db, db.utm_q])
    for a in SPLITS:
        for b in SPLITS:
            if a < b:
                d = np.sqrt(((pos[a][:, None] - pos[b][None]) ** 2).sum(-1)).min()
                assert d > 25.0, f"{a} and {b} positions only {d:.1f} m apart"
    city = load_city(tiny_root)
    for split in SPLITS:
        db = load_dbstruct(_mat(tiny_root, split))
        assert set(city.region_of(city.from_utm(db.utm_db))) == {split}


@pytest.mark.parametrize("preset", ["tiny", "demo"])
def test_scene_views_never_show_a_val_or_test_place(preset):
    """Every scene-pretraining view stands more than 25 m (a positive's radius) from every val / test
    database place; before, a buffer block's facades on the val / test boundary streets were drawn
    (312 of the demo city's 2,420 views within 12 m of a val / test place)."""
    from scipy.spatial import cKDTree

    from src.data.synthetic import SyntheticCity
    from src.data.synthetic.dataset import plan_places, plan_split

    city = SyntheticCity.generate(seed=0, preset=preset)
    places = plan_places(city)
    views = np.array([[it["x"], it["y"]] for it in places["train"] + places["val"]])
    held = np.array([[d["x"], d["y"]] for s in ("val", "test") for d in plan_split(city, s)["db"]])
    dist, _ = cKDTree(held).query(views)
    assert dist.min() > 25.0, f"{int((dist <= 25).sum())} scene views within 25 m of a val / test place"
    assert len(places["categories"]) >= 10 and "/l/lakeside" in places["categories"]


def test_places365_lists_are_consistent(tiny_root):
    root = tiny_root / "places365"
    cats = [ln.split() for ln in (root / "categories_places365.txt").read_text().splitlines()]
    names = [c for c, _ in cats]
    assert [int(i) for _, i in cats] == list(range(len(cats)))
    assert names == sorted(names) and len(names) >= 10
    for c in names:
        assert re.fullmatch(r"/[a-z]/[a-z_]+", c) and c[1] == c.split("/")[2][0]
    assert "/p/park_edge" in names and "/b/brick_row" in names
    size = read_manifest(tiny_root)["config"]["places_size"]
    train = [ln.split() for ln in (root / "places365_train_standard.txt").read_text().splitlines()]
    assert train
    for path, label in train:
        assert path.startswith(names[int(label)] + "/") and re.search(r"/\d{8}\.jpg$", path)
        img = cv2.imread(str(root / "data_256" / path.lstrip("/")))
        assert img is not None and img.shape == (size, size, 3)
        assert (root / "data_256_standard" / path.lstrip("/")).is_file()
    val = [ln.split() for ln in (root / "places365_val.txt").read_text().splitlines()]
    assert [p for p, _ in val] == [f"Places365_val_{i:08d}.jpg" for i in range(1, len(val) + 1)]
    for path, label in val:
        assert 0 <= int(label) < len(names)
        assert cv2.imread(str(root / "val_256" / path)).shape == (size, size, 3)


def test_torchvision_places365_reads_the_layout(tiny_root):
    """torchvision's class reads the files; only its md5 check of the official lists must be skipped."""
    from torchvision.datasets import Places365

    root = tiny_root / "places365"
    with pytest.raises(RuntimeError, match="corrupted"):
        Places365(str(root), split="val", small=True, download=False)

    class NoMd5(Places365):
        def _check_integrity(self, file, md5, download):
            return os.path.isfile(file)

    names = [ln.split()[0] for ln in (root / "categories_places365.txt").read_text().splitlines()]
    for split in ("train-standard", "val"):
        ds = NoMd5(str(root), split=split, small=True, download=False)
        assert ds.classes == names
        img, target = ds[len(ds) - 1]
        assert img.size == (read_manifest(tiny_root)["config"]["places_size"],) * 2
        assert 0 <= target < len(names)


def test_manifest_records_config_and_conventions(tiny_root):
    m = read_manifest(tiny_root)
    cfg = preset_config("tiny")
    for k, v in cfg.items():
        assert m["config"][k] == v
    assert m["config"]["seed"] == 0 and len(m["hash"]) == 64
    assert m["conventions"]["utm_offset"] == list(UTM_OFFSET)
    for split in SPLITS:
        db = load_dbstruct(_mat(tiny_root, split))
        assert m["splits"][split]["db_images"] == db.num_images
        assert m["splits"][split]["queries"] == db.num_queries


def test_loaded_city_renders_the_dataset_images(tiny_root):
    """load_city(root) rebuilds the world: re-rendering a database entry gives the same JPEG bytes."""
    import json

    from src.data.synthetic import Pose

    city = load_city(tiny_root)
    cfg = read_manifest(tiny_root)["config"]
    meta = json.loads((tiny_root / "meta" / "val.json").read_text())
    for d in meta["db"][:: max(1, len(meta["db"]) // 5)]:
        img = city.render(Pose(d["x"], d["y"], d["yaw"], d["pitch"]), d["condition"], seed=d["seed"])
        ok, buf = cv2.imencode(".jpg", img[:, :, ::-1].copy(), [cv2.IMWRITE_JPEG_QUALITY, cfg["jpeg_quality"]])
        assert ok and buf.tobytes() == (tiny_root / d["name"]).read_bytes()
