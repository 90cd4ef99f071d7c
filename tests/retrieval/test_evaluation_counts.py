"""Counts and JSON of an evaluation with skipped images; non-finite positions of a duck-typed source."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from omegaconf import OmegaConf

from src.data.sources import PlaceSource
from src.retrieval.evaluation import count_with_positives, evaluate_descriptors, save_results_json
from src.utils.errors import DataError


def _src():
    # q1 near db a, q2 near db b (500 m away); q3 has no database image within 25 m
    return PlaceSource("t", ["a", "b"], ["q1", "q2", "q3"], np.array([[0.0, 0.0], [500.0, 0.0]]),
                       np.array([[1.0, 0.0], [499.0, 0.0], [250.0, 0.0]]))


def test_num_queries_with_positives_counts_only_evaluated_queries_and_db():
    db = np.array([[0, 0], [1, 1]], np.float32)
    q = np.array([[0, 0], [np.nan, np.nan], [1, 1]], np.float32)  # q2 unreadable (skipped)
    r = evaluate_descriptors(q, db, _src(), ns=(1,))
    assert r["skipped"] == {"db": 0, "queries": 1} and r["num_queries"] == 2
    assert r["num_queries_with_positives"] == 1  # q1 only (q3 has none), not q2
    assert r["num_queries_with_positives"] <= r["num_queries"]
    # a skipped database image takes its queries' positives with it
    db[1] = np.nan
    r = evaluate_descriptors(np.array([[0, 0], [1, 1], [1, 1]], np.float32), db, _src(), ns=(1,))
    assert r["num_db"] == 1 and r["num_queries"] == 3 and r["num_queries_with_positives"] == 1
    # nothing skipped: all queries count
    r = evaluate_descriptors(np.zeros((3, 2), np.float32), np.zeros((2, 2), np.float32), _src(), ns=(1,))
    assert r["num_queries_with_positives"] == 2
    assert count_with_positives(_src(), q_idx=[0, 2], db_idx=[1]) == 0


def test_eval_job_positives_warning_counts_evaluated_queries(capsys):
    from src.training.eval_job import _positives_warnings

    w = _positives_warnings({"num_queries": 2, "num_queries_with_positives": 1,
                             "skipped": {"db": 0, "queries": 1}}, 25.0)
    assert len(w) == 1 and w[0].startswith("1 of 2 evaluated queries") and "skipping" in w[0]
    w = _positives_warnings({"num_queries": 2, "num_queries_with_positives": 0,
                             "skipped": {"db": 1, "queries": 0}}, 25.0)
    assert len(w) == 1 and "none of the 2 evaluated queries" in w[0]
    assert _positives_warnings({"num_queries": 2, "num_queries_with_positives": 2,
                                "skipped": {"db": 0, "queries": 0}}, 25.0) == []


def test_non_finite_positions_of_a_duck_typed_source_give_a_clear_error():
    from src.training.eval_job import _no_silent_results

    src = SimpleNamespace(name="duck", utm_db=np.array([[0.0, 0.0], [np.nan, 1.0]]), utm_q=np.array([[1.0, 0.0]]),
                          pos_dist_thr=25.0, num_db=2, num_queries=1)
    with pytest.raises(ValueError, match="duck: utm_db holds non-finite"):
        count_with_positives(src)
    cfg = OmegaConf.create({"split": "test", "data": {"splits": {"test": {"mat_path": "/x/bad_test.mat"}}}})
    with pytest.raises(DataError, match=r"^/x/bad_test\.mat: duck: utm_db holds non-finite"):
        _no_silent_results(cfg, None, src, None)


def test_save_results_json_numpy_nan_inf_become_null(tmp_path):
    p = tmp_path / "r.json"
    save_results_json(p, {"recall": {"R@1": np.float64("nan"), "R@5": np.float32("inf"), "R@10": np.float64(50.0),
                                     "R@20": float("-inf")}, "n": np.int64(3), "ok": np.bool_(True)})
    txt = p.read_text()

    def strict(c):
        raise ValueError(f"non-JSON constant {c}")

    assert json.loads(txt, parse_constant=strict) == {"recall": {"R@1": None, "R@5": None, "R@10": 50.0,
                                                                 "R@20": None}, "n": 3, "ok": True}
