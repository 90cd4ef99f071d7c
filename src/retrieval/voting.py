"""Reference position from the top-25 retrieved database images ("the location that appears most often").

Rule (deterministic, order-independent apart from the rank tie-break)
--------------------------------------------------------------------
1. Keep the ``top`` (25) best-ranked candidates (rank = order given, or ``ranks``; lower is
   better). Candidates with non-finite positions are ignored.
2. The *support* of candidate i is the number of kept candidates within ``radius`` metres of it
   (itself included): the neighbourhood ``C_i``. ``radius`` defaults to **10 m**, the NetVLAD
   training-positive radius: two database images less than 10 m apart show "the same place"
   (Pittsburgh's 24 images per place share one position, so they always vote together).
   ``radius=0`` counts only identical positions.
3. The winner is the candidate with the largest support; **ties are broken by the best (lowest)
   rank** among the tied candidates. Hence the top-1 candidate wins unless some other
   neighbourhood is strictly larger than the top-1's.
4. The returned position is the winner's own database position (``mode="best"``, default: an
   actual database location) or the mean of its neighbourhood ``C_i`` (``mode="mean"``).

With all candidates far apart (support 1 each) the rule returns the top-1 candidate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_RADIUS = 10.0
DEFAULT_TOP = 25


@dataclass
class VoteResult:
    """Outcome of :func:`vote`: ``winner`` indexes the input candidate array."""

    winner: int
    members: np.ndarray   # input indices of the winner's neighbourhood, best rank first
    support: int          # len(members)
    position: np.ndarray  # (2,) reference position (per ``mode``)


def vote_details(candidate_positions: np.ndarray, ranks: np.ndarray | None = None,
                 radius: float = DEFAULT_RADIUS, top: int = DEFAULT_TOP, mode: str = "best") -> VoteResult:
    """Full voting result (see the module docstring for the rule)."""
    pos = np.asarray(candidate_positions, dtype=np.float64)
    if pos.shape in ((2,), (0,)):  # a single candidate, or none (-> "no finite candidate positions" below)
        pos = pos.reshape(-1, 2)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"candidate positions must be (K, 2) (x, y per candidate, best first), got shape {pos.shape}")
    k = len(pos)
    if mode not in ("best", "mean"):
        raise ValueError(f"mode must be 'best' or 'mean', got {mode!r}")
    r = np.arange(k, dtype=np.float64) if ranks is None else np.asarray(ranks, dtype=np.float64).ravel()
    if len(r) != k:
        raise ValueError(f"{len(r)} ranks for {k} candidates")
    order = np.lexsort((np.arange(k), r))  # rank order, ties by input order
    order = order[np.isfinite(pos[order]).all(1)][:top]
    if order.size == 0:
        raise ValueError("no finite candidate positions to vote on")
    p = pos[order]
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    near = d2 <= float(radius) ** 2
    support = near.sum(1)
    w = int(np.argmax(support))  # first maximum = best rank among the tied (order is rank order)
    members = order[near[w]]
    position = pos[order[w]].copy() if mode == "best" else pos[members].mean(0)
    return VoteResult(winner=int(order[w]), members=members, support=int(support[w]), position=position)


def vote(candidate_positions: np.ndarray, ranks: np.ndarray | None = None, radius: float = DEFAULT_RADIUS,
         top: int = DEFAULT_TOP) -> int:
    """Index (into ``candidate_positions``) of the winning candidate."""
    return vote_details(candidate_positions, ranks, radius=radius, top=top).winner


def reference_position(candidate_positions: np.ndarray, radius: float = DEFAULT_RADIUS, top: int = DEFAULT_TOP,
                       ranks: np.ndarray | None = None, mode: str = "best") -> np.ndarray:
    """(2,) reference position among the top-``top`` candidates (K, 2), ranked best first."""
    return vote_details(candidate_positions, ranks, radius=radius, top=top, mode=mode).position
