"""``index_params`` of ``src.retrieve`` (faiss IVF / HNSW settings) checked before any image is described,
one line naming the setting; ``nlist`` above the number of database vectors named too; the numpy exact
backend's memory within its documented bound."""
from __future__ import annotations

import subprocess
import sys
import tracemalloc

import numpy as np
import pytest
import torch
from omegaconf import open_dict

from src.retrieval import folder_search
from src.retrieval.search import build_index, exact_topk
from src.retrieve import retrieve
from src.utils.errors import DataError
from tests.conftest import REPO, compose_cfg
from tests.retrieval.conftest import PLACE_BGR, _img


class _CountingColour(torch.nn.Module):
    """Mean colour descriptor that counts the batches it describes."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def forward(self, x):
        self.calls += 1
        return torch.nn.functional.normalize(x.mean((2, 3)) + 3.0, dim=1)


def _folders(tmp_path, n_per_place=3):
    for p, bgr in enumerate(PLACE_BGR):
        for j in range(n_per_place):
            _img(tmp_path / "db" / f"p{p}" / f"@{100.0 * p}@{2.0 * j}@17@T@@@@@@@@@@@.png", bgr, noise=3,
                 seed=10 * p + j)
        _img(tmp_path / "q" / f"@{100.0 * p}@5.0@17@T@@@@@@@@@@@.jpg", bgr, hw=(20, 14), noise=3, seed=100 + p)
    return tmp_path / "db", tmp_path / "q"


def _run(tmp_path, monkeypatch, *opts):
    model = _CountingColour()
    monkeypatch.setattr(folder_search, "load_model", lambda ckpt, device: model)
    db, q = _folders(tmp_path)
    cfg = compose_cfg("retrieve", [f"database={db}", f"queries={q}", "ckpt_path=unused.ckpt", "k=3",
                                   "image_size=null", "progress=false", "grids=false", "device=cpu", *opts], tmp_path)
    with open_dict(cfg):
        cfg.output = str(tmp_path / "out")
    return model, db, cfg


@pytest.mark.parametrize("opts, msg", [
    (["index=hnsw", "+index_params.efSearch=64"], r"index_params.efSearch=64: not an index setting; expected one of "
                                                  r"nlist, nprobe, hnsw_m, ef_search"),
    (["index=ivf", "+index_params.kind=hnsw"], r"index_params.kind='hnsw': not an index setting"),
    (["index=ivf", "+index_params.backend=numpy"], r"index_params.backend='numpy': not an index setting"),
    (["index_params=5"], r"index_params=5: expected a mapping of index settings \(nlist, "),
    (["index=ivf", "+index_params.nprobe=0"], r"index_params.nprobe=0: expected an integer >= 1$"),
    (["index=ivf", "+index_params.nlist=0"], r"index_params.nlist=0: expected an integer >= 1 or null"),
    (["index=ivf", "+index_params.nlist=2.5"], r"index_params.nlist=2.5: expected an integer >= 1 or null"),
    (["index=hnsw", "+index_params.hnsw_m=0"], r"index_params.hnsw_m=0: expected an integer in \[2, "),
    (["index=hnsw", "+index_params.hnsw_m=1"], r"index_params.hnsw_m=1: expected an integer in \[2, "),
    (["index=hnsw", "+index_params.ef_search=true"], r"index_params.ef_search=True: expected an integer in \[1, "),
    (["index=hnsw", "+index_params.ef_construction=-3"], r"index_params.ef_construction=-3: expected an integer"),
    (["index=ivf", "+index_params.seed=-1"], r"index_params.seed=-1: expected an integer >= 0"),
    (["index=ivf", "+index_params.max_train=0"], r"index_params.max_train=0: expected an integer >= 1"),
    (["index=auto", "+index_params.exact_limit=abc"], r"index_params.exact_limit='abc': expected an integer >= 1"),
    (["index=ivf", "+index_params.nlist=5", "+index_params.max_train=3"],
     r"index_params.max_train=3: fewer training vectors than the 5 lists \(index_params.nlist\)"),
    # more lists than the 12 database images: said before they are described (not a faiss RuntimeError)
    (["index=ivf", "+index_params.nlist=13"], r"index_params.nlist=13: more lists than the 12 database descriptors"),
])
def test_bad_index_params_are_one_line_before_any_image_is_described(tmp_path, monkeypatch, opts, msg):
    model, db, cfg = _run(tmp_path, monkeypatch, *opts)
    with pytest.raises(DataError, match=msg) as e:
        retrieve(cfg)
    assert "\n" not in str(e.value)
    assert model.calls == 0                                   # no image described
    assert not (db / ".pdr_vpr_index").exists() and not (tmp_path / "out").exists()


@pytest.mark.parametrize("opts", [["index=ivf", "+index_params.nlist=12", "+index_params.nprobe=12",
                                   "+index_params.max_train=12", "+index_params.seed=3"],
                                  ["index=ivf", "+index_params.nlist=null"],
                                  ["index=ivf"],      # 12 vectors: the default is 1 list (faiss warns), all probed
                                  ["index=hnsw", "+index_params.hnsw_m=2", "+index_params.ef_search=16",
                                   "+index_params.ef_construction=8"],
                                  ["index=auto", "+index_params.exact_limit=1", "+index_params.nlist=2",
                                   "+index_params.nprobe=2"],
                                  ["index=exact", "+index_params.nlist=3"]])   # exact search takes no index: unused
def test_valid_index_params_retrieve_the_right_place(tmp_path, monkeypatch, opts):
    model, db, cfg = _run(tmp_path, monkeypatch, *opts)
    rep = retrieve(cfg)
    assert model.calls > 0 and rep["index"]["extracted"] == 12
    assert rep["index"]["kind"] == {"auto": "ivf"}.get(str(cfg.index), str(cfg.index))   # auto: N * D > exact_limit
    assert rep["recall"]["R@1"] == 100.0                      # every query's colour is its own place's


def test_build_index_names_nlist_and_keeps_its_default():
    rng = np.random.default_rng(0)
    db = rng.standard_normal((30, 8)).astype(np.float32)
    with pytest.raises(DataError, match=r"^index_params.nlist=31: more lists than the 30 database descriptors; "
                                        r"give at most 30, or leave it unset \(here 1\)$"):
        build_index(db, kind="ivf", nlist=31)
    for bad, msg in [({"nlist": 0}, "nlist=0"), ({"nprobe": 0}, "nprobe=0"), ({"hnsw_m": 0}, "hnsw_m=0")]:
        with pytest.raises(DataError, match=rf"^index_params.{msg}: expected an integer"):
            build_index(db, kind="ivf" if "hnsw_m" not in bad else "hnsw", **bad)
    with pytest.raises(DataError, match=r"^index_params.max_train=5: fewer training vectors than the 7 lists "
                                        r"\(index_params.nlist, the default\)"):
        build_index(np.tile(db, (10, 1)), kind="ivf", max_train=5)       # default nlist: 300 // 39 = 7
    # nlist None: the default (1 list for fewer than 39 vectors), exact results with every list probed
    ivf = build_index(db, kind="ivf", nlist=None)
    assert ivf.index.nlist == 1
    _, i = ivf.search(db[:5], 3)
    np.testing.assert_array_equal(i[:, 0], np.arange(5))
    assert build_index(db, kind="ivf", nlist=np.int64(30), nprobe=np.int64(30)).index.nlist == 30


def test_numpy_exact_backend_stays_within_its_documented_memory():
    """Peak extra memory ~ q_block * db_block * 5 bytes (the docstring of exact_topk): the argpartition
    indices of a whole block (int64, twice the distances) are no longer held, nor two blocks at once."""
    rng = np.random.default_rng(0)
    q_block, db_block, k = 256, 4096, 10
    db = rng.standard_normal((3 * db_block + 100, 16)).astype(np.float32)
    q = rng.standard_normal((2 * q_block, 16)).astype(np.float32)
    exact_topk(q[:2], db[:50], 2, backend="numpy")            # warm up
    tracemalloc.start()
    try:
        d, i = exact_topk(q, db, k, backend="numpy", q_block=q_block, db_block=db_block)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    bound = q_block * db_block * 5 + (1 << 20)                # + 1 MB: norms, candidates, outputs (~0.2 MB)
    assert peak <= bound, (peak, bound)
    wd, wi = exact_topk(q, db, k, backend="torch")
    np.testing.assert_array_equal(i, wi)


@pytest.mark.slow
def test_cli_refuses_a_bad_index_param_with_one_line(tmp_path):
    cmd = [sys.executable, "-m", "src.retrieve", f"database={tmp_path / 'db'}", f"queries={tmp_path / 'q'}",
           "ckpt_path=x.ckpt", f"output={tmp_path / 'out'}", f"hydra.run.dir={tmp_path / 'run'}", "index=ivf",
           "+index_params.nprobe=0"]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == ["error: index_params.nprobe=0: expected an integer >= 1"]
