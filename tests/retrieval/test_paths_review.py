"""Paths review, ``src.retrieve``: grid file names cut by UTF-8 bytes (a CJK query name over 255 bytes ended the
run after the whole search, leaving an empty grids/), a grid that cannot be written keeps the CSV / JSON,
``output=`` inside the database or query folder refused before any work (its grids were listed as database
images on the next run), and an index cache folder that cannot be written said before any descriptor is
extracted (a read-only database mount), while a read-only prebuilt cache is still searched."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from omegaconf import open_dict
from PIL import Image

from src.retrieval import folder_search, index as index_mod
from src.retrieval.folder_search import _grid_names, _safe_name, retrieve_folders
from src.retrieve import retrieve
from src.utils.errors import DataError
from src.utils.io import OutputWriteError
from tests.conftest import compose_cfg
from tests.retrieval.test_retrieve_index import ScaledColour

CJK = "北京市海淀区中关村大街" * 5   # 55 characters, 165 bytes: a valid folder or file name


def _folders(tmp_path: Path, q_names=("q0.png", "q1.png")) -> tuple[Path, Path]:
    db, q = tmp_path / "db", tmp_path / "q"
    db.mkdir()
    for i, c in enumerate([(200, 0, 0), (0, 200, 0), (0, 0, 200)]):
        Image.new("RGB", (16, 12), c).save(db / f"d{i}.png")
    for i, n in enumerate(q_names):
        (q / n).parent.mkdir(parents=True, exist_ok=True)
        Image.new("RGB", (16, 12), [(200, 0, 0), (0, 200, 0)][i % 2]).save(q / n)
    return db, q


def _retrieve(db, q, out, logs=None, **kw):
    return retrieve_folders(ScaledColour(), db, q, k=2, output_dir=out, image_size=(12, 16), progress=False,
                            recall_ns=(1,), cache_dir=out.parent / "cache",
                            log=logs.append if logs is not None else (lambda s: None), **kw)


# --------------------------------------------------------------------- bug 2: grid names in bytes ----

def test_grid_names_stay_within_the_file_name_limit_in_bytes():
    names = [f"{CJK}/{CJK}_1.jpg", f"{CJK}/{CJK}_2.jpg", f"{CJK}/{CJK}_1.png", "a.jpg", "a.png"]
    grids = _grid_names(names)
    assert len(set(grids)) == len(grids)          # distinct: the hash is of the whole name
    assert all(len(g.encode("utf-8")) <= 255 for g in grids)
    assert all(len(_safe_name(n).encode("utf-8")) <= 120 for n in names)
    assert _safe_name("x" * 300) != _safe_name("x" * 301)
    assert _safe_name("plain_name") == "plain_name"
    # the "~N" suffix of names that clash after cutting stays within the limit too
    same = _grid_names([f"{CJK * 3}.jpg"] * 3)
    assert len(set(same)) == 3 and all(len(g.encode("utf-8")) <= 255 for g in same)
    # never a half character
    for n in names:
        _safe_name(n).encode("utf-8").decode("utf-8")


def test_query_in_long_cjk_sub_folders_writes_its_grid(tmp_path):
    db, q = _folders(tmp_path, (f"{CJK}/{CJK}_1.jpg", "plain.jpg"))
    out = tmp_path / "out"
    rep = _retrieve(db, q, out)
    written = sorted(p.name for p in (out / "grids").iterdir())
    assert sorted(r["grid"] for r in rep["results"]) == written and len(written) == 2
    assert all(len(n.encode("utf-8")) <= 255 for n in written)


def test_a_grid_that_cannot_be_written_keeps_the_csv_and_json(tmp_path, monkeypatch):
    db, q = _folders(tmp_path)
    out = tmp_path / "out"

    def fail(path, rgb, shown=None):
        raise OutputWriteError.of(shown or path, OSError(28, "No space left on device"))

    monkeypatch.setattr(folder_search, "_write_png", fail)
    logs: list[str] = []
    rep = _retrieve(db, q, out, logs)
    assert sorted(p.name for p in out.iterdir()) == ["retrieval.csv", "retrieval.json"]   # no empty grids/
    assert "grids" not in rep and all("grid" not in r for r in rep["results"])
    saved = json.loads((out / "retrieval.json").read_text())
    assert len(saved["results"]) == 2 and all("grid" not in r for r in saved["results"])
    assert any(s.startswith("[warn] grids not written") and "No space left on device" in s for s in logs)


def test_a_run_that_writes_nothing_leaves_no_empty_folders(tmp_path, monkeypatch):
    db, q = _folders(tmp_path)
    out = tmp_path / "new" / "out"

    def fail(path, obj):
        raise OutputWriteError.of(path, OSError(28, "No space left on device"))

    monkeypatch.setattr(folder_search, "atomic_write_json", fail)
    with pytest.raises(DataError, match="No space left on device"):
        _retrieve(db, q, out)
    assert not out.exists()


# ------------------------------------------------------------- src.retrieve: paths before any work ----

def _cfg(tmp_path, monkeypatch, db, q, out, *opts):
    def no_model(*a, **k):
        raise AssertionError("the model was loaded: the check came after the work started")

    monkeypatch.setattr(folder_search, "load_model", no_model)
    cfg = compose_cfg("retrieve", [f"database={db}", f"queries={q}", "ckpt_path=unused.ckpt", "k=2",
                                   "image_size=null", "progress=false", "device=cpu", *opts], tmp_path)
    with open_dict(cfg):
        cfg.output = str(out)
    return cfg


@pytest.mark.parametrize("where, key", [("db/res", "database"), ("db", "database"), ("db/a/b", "database"),
                                        ("q/res", "queries")])
def test_output_inside_the_database_or_query_folder_is_refused(tmp_path, monkeypatch, where, key):
    db, q = _folders(tmp_path)
    cfg = _cfg(tmp_path, monkeypatch, db, q, tmp_path / where)
    with pytest.raises(DataError) as e:
        retrieve(cfg)
    msg = str(e.value)
    assert msg.startswith(f"{tmp_path / where}: output is inside the {key} folder {tmp_path / where.split('/')[0]}") \
        and "set output= to a folder outside it" in msg and "\n" not in msg
    assert not (tmp_path / where / "grids").exists()


def test_output_beside_or_hidden_in_the_database_is_fine(tmp_path, monkeypatch):
    db, q = _folders(tmp_path)
    monkeypatch.setattr(folder_search, "load_model", lambda ckpt, device: ScaledColour())
    for out in (tmp_path / "dbx", db / ".results"):   # "dbx" only shares the prefix; hidden folders are not listed
        cfg = compose_cfg("retrieve", [f"database={db}", f"queries={q}", "ckpt_path=unused.ckpt", "k=2",
                                       "image_size=null", "progress=false", "device=cpu"], tmp_path)
        with open_dict(cfg):
            cfg.output = str(out)
        rep = retrieve(cfg)
        assert rep["num_db"] == 3 and (out / "retrieval.json").is_file()


def _read_only(monkeypatch, folder: Path) -> None:
    """``folder`` and everything below it read-only for os.access (root passes a chmod, so it is simulated)."""
    real = os.access

    def access(path, mode, *a, **k):
        p = os.path.realpath(path)
        if mode & os.W_OK and (p == str(folder) or p.startswith(str(folder) + os.sep)):
            return False
        return real(path, mode, *a, **k)

    monkeypatch.setattr(os, "access", access)


def test_unwritable_cache_folder_said_before_the_model_is_loaded(tmp_path, monkeypatch):
    db, q = _folders(tmp_path)
    _read_only(monkeypatch, db.resolve())
    cfg = _cfg(tmp_path, monkeypatch, db, q, tmp_path / "out")
    with pytest.raises(DataError) as e:
        retrieve(cfg)
    assert str(e.value) == (f"{db / '.pdr_vpr_index'}: cannot write the index cache (folder {db} is not "
                            f"writable); set cache_dir= to a writable folder")
    # cache_dir= elsewhere: the same read-only database is searched
    monkeypatch.setattr(folder_search, "load_model", lambda ckpt, device: ScaledColour())
    with open_dict(cfg):
        cfg.cache_dir = str(tmp_path / "cache")
    assert retrieve(cfg)["index"]["extracted"] == 3


def test_read_only_prebuilt_cache_is_reused_and_a_miss_is_said_before_extraction(tmp_path, monkeypatch):
    db, q = _folders(tmp_path)
    monkeypatch.setattr(folder_search, "load_model", lambda ckpt, device: ScaledColour())
    cfg = compose_cfg("retrieve", [f"database={db}", f"queries={q}", "ckpt_path=unused.ckpt", "k=2",
                                   "image_size=null", "progress=false", "device=cpu"], tmp_path)
    with open_dict(cfg):
        cfg.output = str(tmp_path / "out")
    retrieve(cfg)                                   # builds <db>/.pdr_vpr_index/
    _read_only(monkeypatch, db.resolve())
    os.utime(db / "d0.png")                         # touched, same bytes: the stats refresh is skipped, not an error
    assert retrieve(cfg)["index"]["reused"] is True
    # another model: nothing to reuse in the read-only cache, said before any image is described
    extracted = []
    real_extract = folder_search.extract
    monkeypatch.setattr(folder_search, "extract", lambda *a, **k: extracted.append(a[1]) or real_extract(*a, **k))
    monkeypatch.setattr(folder_search, "load_model", lambda ckpt, device: ScaledColour((1.0, 2.0, 3.0)))
    with pytest.raises(DataError, match=r"\.pdr_vpr_index: cannot write the index cache \(folder .* is not "
                                        r"writable\); set cache_dir= to a writable folder$"):
        retrieve(cfg)
    assert extracted == []
    assert index_mod.cache_dir_problem(tmp_path / "elsewhere") is None
