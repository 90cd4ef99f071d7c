"""Dataset loaders on fixtures written in the real on-disk formats."""
from __future__ import annotations

import lzma
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from src.data.dbstruct import DbStruct, save_dbstruct
from src.data.sources import PlaceSource, load_pitts, load_tokyo247, load_tokyotm, load_utm_folders, parse_utm_name
from src.data import tokyo
from src.utils.errors import DataError

from ._vpr_files import write_image

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "vpr"


# ------------------------------------------------------------------------------ Pittsburgh
def test_load_pitts_reads_paths_positions_and_thresholds(pitts_root):
    root, db = pitts_root
    src = load_pitts("pitts30k_test.mat", root)  # relative: found under root/datasets
    assert src.name == "pitts30k_test"
    assert src.num_db == 8 and src.num_queries == 4
    assert src.db_paths[3] == str((root / db.db_image_fns[3]).resolve())
    assert src.q_paths[1] == str((root / "queries_real" / db.q_image_fns[1]).resolve())
    assert all(Path(p).is_file() for p in src.db_paths + src.q_paths)
    np.testing.assert_array_equal(src.utm_db, db.utm_db)
    np.testing.assert_array_equal(src.utm_q, db.utm_q)
    assert src.pos_dist_thr == 25.0 and src.train_pos_thr == pytest.approx(10.0)
    assert src.q_conditions is None and src.db_panorama is None


def test_load_pitts_condition_pattern(tmp_path):
    root = tmp_path / "city"
    q_names = ["q/0000_day.jpg", "q/0001_sunset.jpg", "q/0002_night.jpg"]
    db = DbStruct("test", ["d/0.jpg"], np.zeros((1, 2)), q_names, np.zeros((3, 2)))
    save_dbstruct(db, root / "datasets" / "synthetic_test.mat")
    src = load_pitts(root / "datasets" / "synthetic_test.mat", root, check_files=False,
                     condition_pattern=r"_(day|sunset|night)\.[a-z]+$")
    assert src.q_conditions == ["day", "sunset", "night"]
    with pytest.raises(DataError, match="condition_pattern"):
        load_pitts(root / "datasets" / "synthetic_test.mat", root, check_files=False,
                   condition_pattern=r"_(dawn)\.jpg$")


def test_load_pitts_query_names_with_folder_prefix(tmp_path):
    root = tmp_path / "p"
    db = DbStruct("test", ["000/a.jpg"], np.zeros((1, 2)), ["queries_real/000/b.jpg"], np.zeros((1, 2)))
    save_dbstruct(db, root / "datasets" / "pitts30k_val.mat")
    write_image(root / "000" / "a.jpg", 0)
    write_image(root / "queries_real" / "000" / "b.jpg", 1)
    src = load_pitts("pitts30k_val.mat", root)
    assert src.q_paths == [str(root.resolve() / "queries_real" / "000" / "b.jpg")]


def test_missing_dataset_gives_one_clear_error(tmp_path, pitts_root):
    with pytest.raises(DataError) as e:
        load_pitts("pitts30k_test.mat", tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in str(e.value) and "expected" in str(e.value)
    root, _ = pitts_root
    with pytest.raises(DataError) as e:
        load_pitts("pitts30k_val.mat", root)
    assert "pitts30k_val.mat" in str(e.value) and "not found" in str(e.value)
    assert "\n" not in str(e.value)


def test_missing_image_is_named(pitts_root):
    root, db = pitts_root
    (root / "queries_real" / db.q_image_fns[2]).unlink()
    with pytest.raises(DataError) as e:
        load_pitts("pitts30k_test.mat", root)
    assert db.q_image_fns[2].split("/")[-1] in str(e.value) and "1 of 4" in str(e.value)
    # without the file check the loader trusts the list
    assert load_pitts("pitts30k_test.mat", root, check_files=False).num_queries == 4


def test_malformed_mat_is_reported(tmp_path):
    root = tmp_path / "bad"
    (root / "datasets").mkdir(parents=True)
    (root / "datasets" / "pitts30k_test.mat").write_bytes(b"this is not a mat file at all" * 10)
    with pytest.raises(DataError, match="pitts30k_test.mat"):
        load_pitts("pitts30k_test.mat", root)
    scipy.io.savemat(str(root / "datasets" / "other.mat"), {"foo": np.arange(3)})
    with pytest.raises(DataError, match="no variable 'dbStruct'"):
        load_pitts("other.mat", root)


# ------------------------------------------------------------------------------ Tokyo
def test_load_tokyo247_png_conditions_panoramas(tokyo_root):
    root, db = tokyo_root
    src = load_tokyo247(root / "datasets" / "tokyo247.mat", root)
    assert src.num_db == 36 and src.num_queries == 6
    assert all(p.endswith(".png") and Path(p).is_file() for p in src.db_paths)
    assert Path(src.db_paths[13]).stem == Path(db.db_image_fns[13]).stem
    assert all(p.endswith(".jpg") and Path(p).is_file() for p in src.q_paths)
    # 00010..00015: n % 3 == 1 day, 2 sunset, 0 night
    assert src.q_conditions == ["day", "sunset", "night", "day", "sunset", "night"]
    np.testing.assert_array_equal(src.db_panorama, np.repeat([0, 1, 2], 12))
    # lazy mode (no per-file check) still maps .jpg -> .png from the first file
    lazy = load_tokyo247(root / "datasets" / "tokyo247.mat", root, check_files=False)
    assert lazy.db_paths == src.db_paths


def test_tokyo_conventions_on_real_name_lists():
    qf, dbf = SHARED / "tokyo247_imageNames_query.txt", SHARED / "tokyo247_imageNames_index.txt.xz"
    if not (qf.is_file() and dbf.is_file()):
        pytest.skip("../shared Tokyo name lists not available")
    q = qf.read_text().split()
    names = lzma.open(dbf, "rt").read().split()
    cond = tokyo.query_conditions(q)
    assert len(q) == 315 and {c: cond.count(c) for c in tokyo.CONDITIONS} == {"day": 105, "sunset": 105, "night": 105}
    # same-position blocks of 9 (3 directions x 3 conditions) start with a day image
    utm_q = np.load(SHARED / "tokyo247_gt.npz")["utmQ"]
    starts = [0] + [i for i in range(1, len(q)) if not np.allclose(utm_q[i], utm_q[i - 1])]
    assert all(cond[s] == "day" for s in starts) and len(starts) == 35
    pano = tokyo.panorama_ids(names)
    assert len(names) == 75984 and pano.max() + 1 == 6332
    assert np.all(np.bincount(pano) == 12)
    # cutouts of one panorama share one position
    utm_db = np.load(SHARED / "tokyo247_gt.npz")["utmDb"]
    first = np.unique(pano, return_index=True)[1]
    np.testing.assert_allclose(utm_db, utm_db[first][pano], atol=1e-6)


def test_load_tokyotm_timestamps(tokyotm_root):
    root, db = tokyotm_root
    src = load_tokyotm("tokyoTM_train.mat", root)
    assert src.num_db == 3 and src.num_queries == 1
    np.testing.assert_array_equal(src.db_time, db.db_time_stamp)
    np.testing.assert_array_equal(src.q_time, db.q_time_stamp)
    np.testing.assert_array_equal(src.db_panorama, [0, 0, 1])
    assert src.q_paths[0] == str((root / db.q_image_fns[0]).resolve())
    with pytest.raises(DataError, match="TokyoTM"):
        load_tokyo247("tokyoTM_train.mat", root)


# ------------------------------------------------------------------------------ UTM folders
def test_load_utm_folders(utm_root):
    root, db_pos, q_pos = utm_root
    src = load_utm_folders(root, "test")
    assert src.num_db == 3 and src.num_queries == 2
    np.testing.assert_allclose(src.utm_db, db_pos)
    np.testing.assert_allclose(src.utm_q, q_pos)
    assert all(Path(p).is_file() for p in src.db_paths + src.q_paths)
    assert load_utm_folders(root / "images", "test").num_db == 3  # root may be the images folder
    with pytest.raises(DataError, match="split folder 'val'"):
        load_utm_folders(root, "val")


def test_utm_folders_bad_name(utm_root):
    root, _, _ = utm_root
    bad = root / "images" / "test" / "queries" / "no_utm_here.jpg"
    bad.write_bytes((root / "images" / "test" / "database").iterdir().__next__().read_bytes())
    with pytest.raises(DataError, match="no_utm_here.jpg"):
        load_utm_folders(root, "test")
    assert parse_utm_name("x/@1.5@-2.25@17@T@.jpg") == (1.5, -2.25)


def test_utm_folders_skip_hidden_files_and_folders(utm_root):
    """macOS AppleDouble ``._<name>.jpg`` files (whose names parse as positions) and hidden folders
    are not images: they are skipped, as ``folders.list_images`` does."""
    root, db_pos, q_pos = utm_root
    db_dir, q_dir = root / "images" / "test" / "database", root / "images" / "test" / "queries"
    for f in list(db_dir.iterdir()) + list((q_dir / "sub").iterdir()):
        (f.parent / f"._{f.name}").write_bytes(b"\x00\x05\x16\x07 AppleDouble")
    (db_dir / ".thumbs").mkdir()
    write_image(db_dir / ".thumbs" / "@585000.0@4477000.0@17@T@.jpg", 7)
    src = load_utm_folders(root, "test")
    assert src.num_db == 3 and src.num_queries == 2
    assert not any(Path(p).name.startswith(".") or "/." in p for p in src.db_paths + src.q_paths)
    np.testing.assert_allclose(src.utm_db, db_pos)
    np.testing.assert_allclose(src.utm_q, q_pos)


def test_placesource_validation_and_subset():
    s = PlaceSource("s", ["a", "b", "c"], ["q"], np.zeros((3, 2)), np.ones((1, 2)), db_panorama=[0, 0, 1],
                    q_conditions=["day"])
    sub = s.subset(db=[2, 0])
    assert sub.db_paths == ["c", "a"] and sub.db_panorama.tolist() == [1, 0] and sub.q_conditions == ["day"]
    with pytest.raises(ValueError):
        PlaceSource("bad", ["a"], [], np.zeros((2, 2)), np.zeros((0, 2)))


def test_load_pitts_reads_the_synthetic_city(request):
    """The synthetic city writes the Pitts30k layout; the same loader must read it (skips until
    the synthetic writer exists)."""
    synth = pytest.importorskip("src.data.synthetic")
    if not hasattr(synth, "prepare"):
        pytest.skip("src.data.synthetic.prepare not available yet")
    root = Path(request.getfixturevalue("tiny_city"))
    for split in ("train", "val", "test"):
        src = load_pitts(root / "datasets" / f"synthetic_{split}.mat", root,
                         condition_pattern=r"_(day|sunset|night)\.[a-z]+$")
        assert src.num_db > 0 and src.num_queries > 0
        assert all(Path(p).is_file() for p in src.db_paths[:50] + src.q_paths[:50])
        assert set(src.q_conditions) <= {"day", "sunset", "night"}
        assert np.isfinite(src.utm_db).all() and np.isfinite(src.utm_q).all()
