"""Losses for place-recognition training.

The paper's triplet ranking loss (its eq. 7) on **squared** Euclidean descriptor distances:

    L = sum_j max(0, d^2(q, p*) + m - d^2(q, n_j)),   m = 0.1

summed over the mined negatives n_j of a query and averaged over the queries of a batch.
pytorch-NetVlad instead uses ``nn.TripletMarginLoss(margin=sqrt(0.1), p=2)`` on *unsquared*
distances (and divides by the number of negatives); the two are not the same function.
"""
from __future__ import annotations

import torch


def triplet_margin_sq(q: torch.Tensor, p: torch.Tensor, n: torch.Tensor, neg_counts: torch.Tensor | list[int],
                      margin: float = 0.1) -> torch.Tensor:
    """Eq. 7 for a batch of queries with a variable number of negatives each.

    Parameters
    ----------
    q, p : (B, D) query and best-positive descriptors.
    n : (sum(neg_counts), D) negatives, the ``neg_counts[i]`` negatives of query ``i`` in order.
    neg_counts : number of negatives per query (each >= 1).
    margin : m, on squared distances.

    Returns
    -------
    Scalar: mean over queries of the per-query sum over negatives.
    """
    counts = torch.as_tensor(neg_counts, device=q.device, dtype=torch.long)
    if counts.numel() != q.shape[0] or int(counts.sum()) != n.shape[0]:
        raise ValueError(f"neg_counts {counts.tolist()} do not match {q.shape[0]} queries / {n.shape[0]} negatives")
    d_pos = (q - p).pow(2).sum(dim=1)                       # (B,)
    q_rep = torch.repeat_interleave(q, counts, dim=0)
    d_pos_rep = torch.repeat_interleave(d_pos, counts, dim=0)
    d_neg = (q_rep - n).pow(2).sum(dim=1)                   # (sum counts,)
    hinge = torch.clamp(d_pos_rep + margin - d_neg, min=0.0)
    per_query = torch.zeros(q.shape[0], device=q.device, dtype=hinge.dtype).index_add_(
        0, torch.repeat_interleave(torch.arange(q.shape[0], device=q.device), counts), hinge)
    return per_query.mean()
