"""Hard-negative mining under the NetVLAD protocol (Arandjelovic et al., 2016).

For a training query ``q``:

* **positives**: database images within ``pos_thr`` (10 m, the dbStruct's nonTrivPosDistSqThr);
  the *best* positive p* is the one closest to the query in descriptor space;
* **negatives**: database images farther than ``neg_thr`` (25 m, posDistThr) -- i.e. not among
  the "potential positives";
* per query, ``num_neg_samples`` (1,000) negatives are drawn at random and joined with the
  query's *negative cache* (its hardest negatives from the previous time it was mined);
  among them the up to ``num_negs`` (10) hardest **violating** ones are kept, violating meaning
  ``d^2(q, n) < d^2(q, p*) + m`` (squared distances, as in the loss);
* a query with no violating negative contributes nothing this time (as in NetVLAD).

Distances come from a descriptor cache refreshed every ``refresh_every`` queries by the training
module; the miner itself is pure numpy and deterministic given its seed, the epoch and the query.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from src.data.ground_truth import negatives_mask, positives_within


@dataclass
class Triplet:
    query: int            # index into the source's queries
    positive: int         # database index of the best positive
    negatives: np.ndarray  # database indices of the hardest violating negatives (1..num_negs)


class TripletMiner:
    """NetVLAD-protocol miner; see the module docstring."""

    def __init__(self, utm_db: np.ndarray, utm_q: np.ndarray, pos_thr: float = 10.0, neg_thr: float = 25.0,
                 num_neg_samples: int = 1000, num_negs: int = 10, neg_cache_size: int = 10, margin: float = 0.1,
                 seed: int = 0):
        if neg_thr < pos_thr:
            raise ValueError(f"neg_thr ({neg_thr}) must be >= pos_thr ({pos_thr})")
        self.num_db = len(utm_db)
        self.pos_thr, self.neg_thr = float(pos_thr), float(neg_thr)
        self.num_neg_samples = int(num_neg_samples)
        self.num_negs = int(num_negs)
        self.margin = float(margin)
        self.seed = int(seed)
        self.positives = positives_within(utm_db, utm_q, pos_thr)
        self.potential_positives = positives_within(utm_db, utm_q, neg_thr)
        #: queries that have at least one training positive (the others are never used)
        self.valid_queries = np.array([i for i, p in enumerate(self.positives) if len(p) > 0], dtype=np.int64)
        self.neg_cache = np.full((len(utm_q), int(neg_cache_size)), -1, dtype=np.int64)

    # ----------------------------------------------------------------- state (checkpointed)
    def state_dict(self) -> dict:
        import torch  # a tensor keeps checkpoints loadable with torch.load(weights_only=True)

        return {"neg_cache": torch.from_numpy(self.neg_cache.copy())}

    def load_state_dict(self, state: dict) -> None:
        cache = state["neg_cache"]
        cache = cache.numpy() if hasattr(cache, "numpy") else np.asarray(cache)
        if cache.shape != self.neg_cache.shape:
            raise ValueError(f"negative cache shape {cache.shape} does not match {self.neg_cache.shape}")
        self.neg_cache = cache.astype(np.int64).copy()

    # ----------------------------------------------------------------- mining
    def rng_for(self, epoch: int, query: int) -> np.random.Generator:
        """Per-(epoch, query) generator: the same draw whatever the batch order or process."""
        return np.random.default_rng([self.seed, int(epoch), int(query)])

    def sample_negatives(self, query: int, rng: np.random.Generator) -> np.ndarray:
        pool = np.flatnonzero(negatives_mask(self.potential_positives[query], self.num_db))
        if len(pool) == 0:
            return pool
        n = min(self.num_neg_samples, len(pool))
        return rng.choice(pool, size=n, replace=False)

    def mine(self, query: int, q_desc: np.ndarray, db_desc: np.ndarray, epoch: int = 0,
             update_cache: bool = True) -> Triplet | None:
        """Mine one query against cached descriptors ``q_desc`` (D,) and ``db_desc`` (N, D)."""
        pos = self.positives[query]
        if len(pos) == 0:
            return None
        d_pos = np.sum((db_desc[pos] - q_desc) ** 2, axis=1)
        best = int(pos[int(np.argmin(d_pos))])
        d_best = float(d_pos.min())
        cached = self.neg_cache[query]
        cand = np.unique(np.concatenate([self.sample_negatives(query, self.rng_for(epoch, query)),
                                         cached[cached >= 0]]))
        if len(cand) == 0:
            return None
        d_neg = np.sum((db_desc[cand] - q_desc) ** 2, axis=1)
        violating = d_neg < d_best + self.margin
        if not violating.any():
            return None
        viol_idx, viol_d = cand[violating], d_neg[violating]
        order = np.argsort(viol_d, kind="stable")[: self.num_negs]
        chosen = viol_idx[order]
        if update_cache:
            row = np.full(self.neg_cache.shape[1], -1, dtype=np.int64)
            k = min(len(chosen), len(row))
            row[:k] = chosen[:k]
            self.neg_cache[query] = row
        return Triplet(query=int(query), positive=best, negatives=chosen.astype(np.int64))
