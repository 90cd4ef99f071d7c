"""``python -m src.retrieve`` on the tiny city's test split laid out as plain folders.

Same top-25 as ``src.evaluate`` on the same checkpoint; the second call reuses the cached index;
changing one database image re-extracts exactly that image.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from omegaconf import open_dict

from src.data.sources import load_pitts
from src.evaluate import evaluate
from src.models.place_model import load_place_model
from src.retrieval.evaluation import evaluate_source
from src.retrieve import retrieve
from tests._own_data import write_tiny_checkpoint
from tests.conftest import REPO, compose_cfg

SIZE = [48, 64]


@pytest.fixture(scope="session")
def city_test_split(tiny_city):
    return load_pitts(tiny_city / "datasets" / "synthetic_test.mat", tiny_city,
                      condition_pattern=r"_(day|sunset|night)\.[a-z]+$")


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory, tiny_city):
    train = load_pitts(tiny_city / "datasets" / "synthetic_train.mat", tiny_city)
    return write_tiny_checkpoint(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt", train.db_paths[::8], SIZE)


@pytest.fixture
def folders(tmp_path, tiny_city, city_test_split):
    """The test split as plain folders: database + positions.csv, queries without positions."""
    src = city_test_split
    db, q = tmp_path / "db", tmp_path / "q"
    lines = ["name,east,north"]
    for p, (e, n) in zip(src.db_paths, src.utm_db):
        rel = Path(p).relative_to(tiny_city).as_posix()
        (db / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, db / rel)
        lines.append(f"{rel},{float(e)!r},{float(n)!r}")
    (db / "positions.csv").write_text("\n".join(lines) + "\n")
    qlines = ["name,east,north"]
    for p, (e, n) in zip(src.q_paths, src.utm_q):
        rel = Path(p).relative_to(tiny_city / "queries_real").as_posix()
        (q / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, q / rel)
        qlines.append(f"{rel},{float(e)!r},{float(n)!r}")
    qcsv = tmp_path / "query_positions.csv"       # not beside the queries: only used when asked for
    qcsv.write_text("\n".join(qlines) + "\n")
    return db, q, qcsv


def _cfg(tmp_path, db, q, ckpt, extra=()):
    cfg = compose_cfg("retrieve", [f"database={db}", f"queries={q}", f"ckpt_path={ckpt}",
                                   f"image_size=[{SIZE[0]},{SIZE[1]}]", "progress=false", *extra], tmp_path)
    with open_dict(cfg):
        cfg.output = str(tmp_path / "out")
    return cfg


def _names(paths, root):
    return [Path(p).relative_to(root).as_posix() for p in paths]


def test_same_top25_as_evaluate_then_reuse_then_rebuild(tmp_path, tiny_city, city_test_split, tiny_ckpt, folders):
    db, q, _ = folders
    src = city_test_split
    # src.evaluate's code path on the dbStruct split
    model = load_place_model(tiny_ckpt)
    ev = evaluate_source(model, src, image_size=SIZE, batch_size=32, progress=False)
    ev_names = [[Path(src.db_paths[i]).relative_to(tiny_city).as_posix() for i in row] for row in ev["predictions"]]
    q_names = _names(src.q_paths, tiny_city / "queries_real")

    t0 = time.perf_counter()
    first = retrieve(_cfg(tmp_path / "r1", db, q, tiny_ckpt))
    t_first = time.perf_counter() - t0
    assert first["index"]["reused"] is False and first["index"]["extracted"] == src.num_db
    by_query = {r["query"]: [t["name"] for t in r["top"]] for r in first["results"]}
    assert len(by_query) == src.num_queries
    for qn, expect in zip(q_names, ev_names):
        assert by_query[qn] == expect, qn
    assert first["recall"] is None                       # queries carry no position
    assert all(r["position"] is None for r in first["results"])
    assert all(t["position"] is not None and t["correct"] is None for r in first["results"] for t in r["top"])
    assert len(list((tmp_path / "r1" / "out" / "grids").glob("*.png"))) == src.num_queries
    rows = (tmp_path / "r1" / "out" / "retrieval.csv").read_text().splitlines()
    assert len(rows) == 1 + 25 * src.num_queries
    saved = json.loads((tmp_path / "r1" / "out" / "retrieval.json").read_text())
    assert saved["results"][0]["top"][0]["name"] == first["results"][0]["top"][0]["name"]

    t0 = time.perf_counter()
    second = retrieve(_cfg(tmp_path / "r2", db, q, tiny_ckpt))
    t_second = time.perf_counter() - t0
    print(f"\nsrc.retrieve on {src.num_db} database images: first call {t_first:.2f} s (index "
          f"{first['timings_s']['index_s']:.2f} s), second call {t_second:.2f} s (index "
          f"{second['timings_s']['index_s']:.2f} s, reused)")
    assert second["index"]["reused"] is True and second["index"]["extracted"] == 0
    assert second["index"]["hashed"] == 0                # unchanged files are not even re-read
    assert [r["top"] for r in second["results"]] == [r["top"] for r in first["results"]]

    # change one database image: only that one is re-extracted, its descriptor changes
    changed = sorted(db.rglob("*.jpg"))[3]
    img = cv2.imread(str(changed))
    cv2.imwrite(str(changed), 255 - img)
    third = retrieve(_cfg(tmp_path / "r3", db, q, tiny_ckpt))
    assert third["index"]["reused"] is False and third["index"]["extracted"] == 1
    assert third["index"]["cache"] == first["index"]["cache"]


def test_recall_equals_evaluate_when_queries_have_positions(tmp_path, tiny_city, tiny_ckpt, folders, monkeypatch):
    import torch

    db, q, qcsv = folders
    cfg = compose_cfg("eval", [f"ckpt_path={tiny_ckpt}", "data.preset=tiny", f"image_size=[{SIZE[0]},{SIZE[1]}]",
                               "log_tensorboard=false"], tmp_path)
    with open_dict(cfg):
        cfg.data.root = str(tiny_city)
        cfg.output = str(tmp_path / "eval.json")
    reads, real_load = [], torch.load
    monkeypatch.setattr(torch, "load", lambda f, *a, **k: (reads.append(str(f)), real_load(f, *a, **k))[1])
    ev = evaluate(cfg)
    monkeypatch.setattr(torch, "load", real_load)
    assert reads.count(str(tiny_ckpt)) == 1          # src.evaluate reads the checkpoint file once
    rep = retrieve(_cfg(tmp_path, db, q, tiny_ckpt, [f"queries_csv={qcsv}"]))
    assert rep["recall"] == pytest.approx(ev["recall"])
    assert rep["num_queries_with_position"] == ev["num_queries"]
    assert any(t["correct"] for r in rep["results"] for t in r["top"])


def test_cli_runs_and_requires_a_checkpoint(tmp_path, tiny_ckpt, folders):
    db, q, _ = folders
    one = sorted(q.rglob("*.jpg"))[0]
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "src.retrieve", f"database={db}", f"queries={one}", f"ckpt_path={tiny_ckpt}",
           "k=5", f"image_size=[{SIZE[0]},{SIZE[1]}]", f"output={out}", f"hydra.run.dir={tmp_path / 'run'}"]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "index built (" in r.stdout and (out / "retrieval.csv").is_file()
    assert len((out / "retrieval.csv").read_text().splitlines()) == 1 + 5
    bad = subprocess.run(cmd[:5] + cmd[6:], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines()[-1].startswith("error: ckpt_path is required")
