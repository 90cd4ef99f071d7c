"""Recall@N on hand-built rankings (expected numbers computed by hand)."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from src.retrieval.recall import RecallAtN, recall_at_n, recall_by_group, recall_from_correct

# positives: q0 {3}, q1 {7, 8}, q2 {} (no positive at all), q3 {1}
POSITIVES = [np.array([3]), np.array([7, 8]), np.array([], dtype=np.int64), np.array([1])]
PRED = np.array([[3, 0, 1, 2, 4],    # first hit at rank 1
                 [0, 1, 2, 8, 9],    # rank 4
                 [0, 1, 2, 3, 4],    # never (no positive -> counts as a miss)
                 [5, 6, 2, 0, 1]])   # rank 5


def test_recall_at_n_hand_computed():
    r = recall_at_n(PRED, POSITIVES, ns=(1, 2, 4, 5))
    assert r == {"R@1": 25.0, "R@2": 25.0, "R@4": 50.0, "R@5": 75.0}
    # N larger than the list length uses the whole list
    assert recall_at_n(PRED[:, :3], POSITIVES, ns=(1, 25)) == {"R@1": 25.0, "R@25": 25.0}


def test_metric_accumulates_across_updates_and_resets():
    correct = torch.from_numpy(np.stack([np.isin(p, s) for p, s in zip(PRED, POSITIVES)]))
    m = RecallAtN(ns=(1, 4, 5))
    m.update(correct[:2])   # q0 hit@1, q1 hit@4
    assert m.compute() == {"R@1": 50.0, "R@4": 100.0, "R@5": 100.0}
    m.update(correct[2:])
    assert m.compute() == {"R@1": 25.0, "R@4": 50.0, "R@5": 75.0}
    assert int(m.total) == 4 and m.hits.tolist() == [1, 2, 3]
    m.reset()
    with pytest.warns(UserWarning, match="before the ``update``"):
        assert all(math.isnan(v) for v in m.compute().values())
    m.update(torch.zeros(3, 0, dtype=torch.bool))  # nothing retrieved: all misses
    assert m.compute()["R@1"] == 0.0
    with pytest.raises(ValueError):
        m.update(torch.zeros(3, dtype=torch.bool))


def test_metric_states_sum_for_ddp():
    # the distributed reduction is a sum of per-rank counts: merging two metrics equals one pass
    correct = torch.rand(50, 10) > 0.8
    a, b, full = RecallAtN(), RecallAtN(), RecallAtN()
    a.update(correct[:20]); b.update(correct[20:]); full.update(correct)
    assert a._reductions["hits"] is not None and a._reductions["total"] is not None
    a.merge_state(b)
    assert a.compute() == pytest.approx(full.compute())


def test_recall_by_group():
    correct = np.array([[1, 0], [0, 0], [0, 1], [1, 1]], dtype=bool)
    r = recall_by_group(correct, ["day", "night", "day", "night"], ns=(1, 2))
    assert list(r) == ["day", "night"]
    assert r["day"] == {"R@1": 50.0, "R@2": 100.0} and r["night"] == {"R@1": 50.0, "R@2": 50.0}
    assert recall_from_correct(correct, (1,)) == {"R@1": 50.0}
