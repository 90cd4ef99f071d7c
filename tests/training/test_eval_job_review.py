"""src.evaluate's results.json records pca_dim (and image_size); an integer query_resize with an image_size
of another long side (queries and database at different scales, e.g. Tokyo's query_resize=640 with
eval.yaml's [120, 160]) is warned about, on stderr and in the JSON. The dataset and the retrieval are
stubbed; the checkpoint, the option checks and the JSON / markdown writing are real."""
from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from src.training import eval_job
from tests.conftest import compose_cfg
from tests.models.test_hubconf import TINY_MSGC, _write_ckpt


@pytest.fixture
def stubbed(monkeypatch):
    import src.retrieval.evaluation as evaluation

    calls = {}
    sources = {"test": SimpleNamespace(name="fake_test", num_queries=2, num_db=10, pos_dist_thr=25.0),
               "train": SimpleNamespace(name="fake_train", num_queries=0, num_db=100, pos_dist_thr=25.0)}

    def fake_evaluate_source(model, source, image_size=None, query_resize=None, pca_dim=None, **kw):
        calls.update(image_size=image_size, query_resize=query_resize, pca_dim=pca_dim)
        return {"name": source.name, "recall": {"R@1": 50.0, "R@5": 100.0}, "num_queries": 2, "num_db": 10,
                "num_queries_with_positives": 2, "skipped": {"db": 0, "queries": 0}, "timing": {},
                "image_size": None if image_size is None else [int(v) for v in image_size],
                "query_resize": query_resize if query_resize is None or isinstance(query_resize, int)
                else [int(v) for v in query_resize]}

    monkeypatch.setattr(eval_job, "prepare_dataset", lambda data, timings: None)
    monkeypatch.setattr(eval_job, "place_sources", lambda data, splits: {s: sources[s] for s in splits})
    monkeypatch.setattr(evaluation, "count_with_positives", lambda source, *a, **k: 2)
    monkeypatch.setattr(evaluation, "evaluate_source", fake_evaluate_source)
    return calls


def _evaluate(tmp_path, overrides):
    _write_ckpt(tmp_path / "m.ckpt", TINY_MSGC)
    cfg = compose_cfg("eval", [f"ckpt_path={tmp_path / 'm.ckpt'}", f"output={tmp_path / 'res.json'}",
                               "log_tensorboard=false", "device=cpu", *overrides], tmp_path / "run")
    out = eval_job.evaluate(cfg)
    return out, json.loads((tmp_path / "res.json").read_text())


def test_results_json_records_pca_dim_and_image_size(tmp_path, stubbed):
    out, saved = _evaluate(tmp_path, ["pca_dim=8", "image_size=[48,64]"])
    assert stubbed["pca_dim"] == 8
    assert saved["pca_dim"] == 8 and out["pca_dim"] == 8
    assert saved["image_size"] == [48, 64] and saved["query_resize"] is None
    assert saved["warnings"] == []


def test_results_json_records_no_pca(tmp_path, stubbed):
    _, saved = _evaluate(tmp_path, ["image_size=[48,64]"])
    assert "pca_dim" in saved and saved["pca_dim"] is None


def test_integer_query_resize_of_another_scale_is_warned(tmp_path, stubbed, capsys):
    _, saved = _evaluate(tmp_path, ["image_size=[120,160]", "query_resize=640"])
    err = capsys.readouterr().err
    warn = [w for w in saved["warnings"] if w.startswith("query_resize=640")]
    assert len(warn) == 1 and "\n" not in warn[0]
    assert "image_size=[120, 160] gives database images 160 px" in warn[0] and "image_size=null" in warn[0]
    assert f"[warn] {warn[0]}" in err


@pytest.mark.parametrize("overrides", [["image_size=[480,640]", "query_resize=640"],   # the same long side
                                       ["image_size=null", "query_resize=640"],       # native database size
                                       ["image_size=[120,160]", "query_resize=[120,160]"],
                                       ["image_size=[120,160]"]])
def test_matching_or_other_query_resize_is_not_warned(tmp_path, stubbed, overrides):
    _, saved = _evaluate(tmp_path, overrides)
    assert not any(w.startswith("query_resize") for w in saved["warnings"])
