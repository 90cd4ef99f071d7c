"""The database index cache of src.retrieval.index: reuse, incremental update, model change, faiss kinds,
a corrupt cache file, atomic single-file writes."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from src.data.folders import load_folder
from src.retrieval.folder_search import extract, open_database, retrieve_folders
from tests.retrieval.conftest import PLACE_BGR, _img


class ScaledColour(torch.nn.Module):
    """Mean colour times a learnable scale per channel (so two instances differ in their weights)."""

    def __init__(self, scale=(1.0, 1.0, 1.0)):
        super().__init__()
        self.scale = torch.nn.Parameter(torch.tensor(scale))

    def forward(self, x):
        return torch.nn.functional.normalize((x.mean((2, 3)) + 3.0) * self.scale, dim=1)


def _db(tmp_path: Path, n_per_place: int = 3) -> Path:
    d = tmp_path / "db"
    for p, bgr in enumerate(PLACE_BGR):
        for j in range(n_per_place):
            _img(d / f"p{p}" / f"{j}.png", bgr, noise=3, seed=10 * p + j)
    return d


def _open(model, folder, **kw):
    return open_database(model, load_folder(folder), image_size=(12, 16), progress=False, log=lambda s: None, **kw)


def test_reuse_update_and_model_change(tmp_path):
    d = _db(tmp_path)
    m = ScaledColour()
    first = _open(m, d)
    assert first.info["reused"] is False and first.info["extracted"] == 12
    cache_files = list((d / ".pdr_vpr_index").glob("*.npz"))
    assert len(cache_files) == 1 and not list((d / ".pdr_vpr_index").glob(".*"))   # one file, no temp left
    again = _open(m, d)
    assert again.info["reused"] is True and again.info["extracted"] == 0 and again.info["hashed"] == 0
    np.testing.assert_array_equal(again.descriptors, first.descriptors)
    # a new image: only it is extracted; the others' descriptors are reused unchanged
    _img(d / "p9" / "new.png", np.array([200, 100, 50], np.uint8))
    upd = _open(m, d)
    assert upd.info["reused"] is False and upd.info["extracted"] == 1 and len(upd.descriptors) == 13
    names = load_folder(d).names
    assert names.index("p9/new.png") == 12
    np.testing.assert_array_equal(upd.descriptors[:12], first.descriptors)
    # a removed image: nothing to extract
    (d / "p0" / "1.png").unlink()
    rem = _open(m, d)
    assert rem.info["extracted"] == 0 and len(rem.descriptors) == 12
    # same bytes, new modification time: re-hashed, not re-extracted
    p = d / "p1" / "0.png"
    p.write_bytes(p.read_bytes())
    touched = _open(m, d)
    assert touched.info["reused"] is True and touched.info["hashed"] == 1
    # another model: its own cache file, built from scratch
    other = _open(ScaledColour((1.0, 2.0, 1.0)), d)
    assert other.info["reused"] is False and other.info["extracted"] == 12
    assert len(list((d / ".pdr_vpr_index").glob("*.npz"))) == 2
    assert not np.allclose(other.descriptors, touched.descriptors)


@pytest.mark.parametrize("kind", ["hnsw", "ivf"])
def test_faiss_index_saved_and_reused(tmp_path, kind):
    d = _db(tmp_path, n_per_place=12)
    m = ScaledColour()
    params = {"nlist": 2, "nprobe": 2} if kind == "ivf" else {}
    built = _open(m, d, index=kind, index_params=params)
    assert built.kind == kind and built._index is not None
    loaded = _open(m, d, index=kind, index_params=params)
    assert loaded.info["reused"] is True and loaded.kind == kind and loaded._index is not None
    q_paths = [str(p) for p in sorted((d / "p2").glob("*.png"))[:2]]
    q, ok = extract(m, q_paths, (12, 16), progress=False)
    exact = _open(m, d)
    for dbi in (built, loaded):
        dist, idx = dbi.search(q, 5)
        ed, ei = exact.search(q, 5)
        assert set(idx[:, 0]) <= set(range(24, 36))         # place 2's images
        np.testing.assert_allclose(np.sort(dist, 1), np.sort(ed, 1), atol=1e-5)


def test_corrupt_cache_is_rebuilt(tmp_path):
    d = _db(tmp_path)
    m = ScaledColour()
    first = _open(m, d)
    first.path.write_bytes(b"not a zip file")
    again = _open(m, d)
    assert again.info["reused"] is False and again.info["extracted"] == 12
    np.testing.assert_allclose(again.descriptors, first.descriptors)


def test_images_without_position_are_retrieved_and_reported(tmp_path):
    d = _db(tmp_path)
    (d / "positions.csv").write_text("name,east,north\np0/0.png,0,0\np0/1.png,2,0\np0/2.png,4,0\n")
    q = tmp_path / "q"
    _img(q / "red.png", PLACE_BGR[0], noise=3, seed=99)
    _img(q / "green.png", PLACE_BGR[1], noise=3, seed=98)
    (tmp_path / "qpos.csv").write_text("name,east,north\nred.png,1,1\ngreen.png,0,0\n")
    lines = []
    rep = retrieve_folders(ScaledColour(), d, q, k=3, output_dir=tmp_path / "out", image_size=(12, 16),
                           queries_csv=tmp_path / "qpos.csv", progress=False, log=lines.append)
    assert any("9 without a position (retrievable, not scored)" in s for s in lines)
    by = {r["query"]: r for r in rep["results"]}
    assert [t["name"].split("/")[0] for t in by["red.png"]["top"]] == ["p0"] * 3
    assert all(t["correct"] for t in by["red.png"]["top"])
    assert [t["name"].split("/")[0] for t in by["green.png"]["top"]] == ["p1"] * 3   # retrieved, no position
    assert all(t["position"] is None and t["correct"] is None for t in by["green.png"]["top"])
    assert rep["recall"]["R@1"] == pytest.approx(50.0)
    grid = cv2.imread(str(tmp_path / "out" / "grids" / "green.png"))
    assert grid is not None and grid.shape[0] == 96 + 8


def test_unreadable_images_under_skip_and_raise(tmp_path):
    """skip: a later unreadable addition is one more invalid row (it crashed the update); raise: an image a
    skip-mode run left unread is read again, and its error names it (a cache must not hide it)."""
    from src.utils.errors import DataError

    d = _db(tmp_path)
    m = ScaledColour()
    _open(m, d, on_error="skip")
    (d / "broken.jpg").write_bytes(b"not an image")
    upd = _open(m, d, on_error="skip")
    assert upd.info["extracted"] == 1 and len(upd.valid) == 13 and upd.valid.sum() == 12
    with pytest.raises(DataError, match="broken.jpg"):
        _open(m, d, on_error="raise")


def test_photos_are_described_upright_and_grid_files_stay_distinct(tmp_path):
    from PIL import Image

    from src.data.images import load_image
    from src.utils.errors import DataError

    rng = np.random.default_rng(0)
    up = rng.integers(0, 255, (80, 60, 3), dtype=np.uint8)          # an upright (portrait) photo
    Image.fromarray(up).save(tmp_path / "upright.png")
    ex = Image.fromarray(np.ascontiguousarray(np.rot90(up, 1)))       # stored sideways, EXIF Orientation 6
    exif = ex.getexif()
    exif[0x0112] = 6
    ex.save(tmp_path / "tagged.png", exif=exif)
    a, b = np.asarray(load_image(tmp_path / "upright.png")), np.asarray(load_image(tmp_path / "tagged.png"))
    np.testing.assert_array_equal(a, b)
    # query names that map to one grid name each get their own file; k is checked up front
    d, q = _db(tmp_path), tmp_path / "q"
    for n in ("a.jpg", "a.png", "sub/x.png", "sub__x.png", "p" * 240 + ".png"):
        _img(q / n, PLACE_BGR[0])
    rep = retrieve_folders(ScaledColour(), d, q, k=3, output_dir=tmp_path / "out", image_size=(12, 16),
                           progress=False, log=lambda s: None)
    files = sorted(p.name for p in (tmp_path / "out" / "grids").glob("*.png"))
    assert len(files) == 5 and sorted(r["grid"] for r in rep["results"]) == files
    with pytest.raises(DataError, match="k must be"):
        retrieve_folders(ScaledColour(), d, q, k=0, output_dir=tmp_path / "out2", progress=False, log=lambda s: None)


def test_positions_csv_names_one_image_once_and_may_start_with_a_blank_line(tmp_path):
    from src.utils.errors import DataError

    d = tmp_path / "db"
    for n in ("a.png", "b.png", "sub/c.png"):
        _img(d / n, PLACE_BGR[1])
    (d / "positions.csv").write_text("name,east,north\nb.png,1,1\n./b.png,2,2\n")
    with pytest.raises(DataError, match="'b.png' is listed twice"):
        load_folder(d)
    (d / "positions.csv").write_text("name,east,north\nsub/c.png,5,5\nc.png,7,7\n")
    with pytest.raises(DataError, match="'sub/c.png' is listed twice"):
        load_folder(d)
    (d / "positions.csv").write_text("\nname,lat,lon\nb.png,35.6,139.7\na.png,35.6001,139.7\n")
    f = load_folder(d)
    assert int(f.has_position.sum()) == 2


def test_a_rerun_into_the_same_output_leaves_no_grid_of_the_previous_run(tmp_path):
    """grids=false: the previous run's grids/*.png are removed (before: they sat beside the new
    retrieval.json); grids=true: only this run's queries have a grid."""
    d, out = _db(tmp_path), tmp_path / "out"
    q1, q2 = tmp_path / "q1", tmp_path / "q2"
    for n in ("a.png", "b.png"):
        _img(q1 / n, PLACE_BGR[0])
    _img(q2 / "c.png", PLACE_BGR[1])
    kw = dict(k=3, output_dir=out, image_size=(12, 16), progress=False, log=lambda s: None)
    retrieve_folders(ScaledColour(), d, q1, **kw)
    assert sorted(p.name for p in (out / "grids").glob("*.png")) == ["a.png", "b.png"]
    retrieve_folders(ScaledColour(), d, q2, **kw)
    assert sorted(p.name for p in (out / "grids").glob("*.png")) == ["c.png"]
    rep = retrieve_folders(ScaledColour(), d, q1, grids=False, **kw)
    assert "grids" not in rep and not (out / "grids").exists()
    assert [r["query"] for r in json.loads((out / "retrieval.json").read_text())["results"]] == ["a.png", "b.png"]
