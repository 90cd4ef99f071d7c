"""Recall@N — the single implementation used by training validation, evaluation and reports.

Recall@N is the percentage of queries for which at least one of the top-N retrieved database
images is a true positive (within ``posDistThr`` = 25 m). A query without any positive counts
as a miss (it stays in the denominator). When fewer than N predictions are given for a query
(``K < N``) all K are used.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torchmetrics import Metric

from src.data.ground_truth import correct_matrix

DEFAULT_NS = (1, 5, 10, 20, 25)


class RecallAtN(Metric):
    """Recall@N as a torchmetrics ``Metric`` (hit counts are summed across processes under DDP).

    Parameters
    ----------
    ns : the N values, e.g. ``(1, 5, 10, 20, 25)``.

    ``update(correct)`` takes a bool tensor (M, K): ``correct[i, j]`` says whether the j-th ranked
    prediction of query i is a true positive. ``compute()`` returns ``{"R@1": float, ...}`` in
    percent (NaN before any update).
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, ns: Sequence[int] = DEFAULT_NS, **kwargs):
        super().__init__(**kwargs)
        ns = tuple(int(n) for n in ns)
        if not ns or min(ns) < 1:
            raise ValueError(f"ns must be positive integers, got {ns}")
        self.ns = ns
        self.add_state("hits", default=torch.zeros(len(ns), dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("total", default=torch.zeros((), dtype=torch.long), dist_reduce_fx="sum")

    def update(self, correct: torch.Tensor) -> None:  # type: ignore[override]
        correct = torch.as_tensor(correct, device=self.hits.device).bool()
        if correct.ndim != 2:
            raise ValueError(f"correct must be (M, K), got shape {tuple(correct.shape)}")
        if correct.shape[1] == 0:
            self.total += correct.shape[0]
            return
        # 0-based rank of the first hit per query (a huge sentinel if none): hit@N <=> first < N
        any_hit = correct.any(1)
        never = torch.full(any_hit.shape, torch.iinfo(torch.long).max, dtype=torch.long, device=correct.device)
        first = torch.where(any_hit, correct.int().argmax(1), never)
        ns = torch.as_tensor(self.ns, device=first.device)
        self.hits += (first[None, :] < ns[:, None]).sum(1)
        self.total += correct.shape[0]

    def compute(self) -> dict[str, float]:  # type: ignore[override]
        total = int(self.total)
        return {f"R@{n}": (100.0 * int(h) / total if total else float("nan")) for n, h in zip(self.ns, self.hits)}


def recall_from_correct(correct: np.ndarray | torch.Tensor, ns: Sequence[int] = DEFAULT_NS) -> dict[str, float]:
    """Recall@N (percent) from a (M, K) bool hit matrix (through :class:`RecallAtN`)."""
    metric = RecallAtN(ns)
    metric.update(torch.as_tensor(np.asarray(correct, dtype=bool)))
    return metric.compute()


def recall_at_n(pred_idx: np.ndarray, positives: list[np.ndarray], ns: Sequence[int] = DEFAULT_NS
                ) -> dict[str, float]:
    """Recall@N (percent) of ranked predictions (M, K) against per-query positive index sets."""
    return recall_from_correct(correct_matrix(pred_idx, positives), ns)


def recall_by_group(correct: np.ndarray, groups: Sequence[str], ns: Sequence[int] = DEFAULT_NS
                    ) -> dict[str, dict[str, float]]:
    """Recall@N per group label (e.g. Tokyo day / sunset / night), groups in first-seen order."""
    correct = np.asarray(correct, dtype=bool)
    labels = np.asarray(list(groups), dtype=object)
    if len(labels) != len(correct):
        raise ValueError(f"{len(labels)} group labels for {len(correct)} queries")
    out: dict[str, dict[str, float]] = {}
    for g in dict.fromkeys(labels.tolist()):
        out[str(g)] = recall_from_correct(correct[labels == g], ns)
    return out
