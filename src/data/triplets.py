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
* a query with no violating negative contributes nothing this time (as in NetVLAD);
* a database image without a descriptor (unreadable and skipped, ``db_valid`` False) takes no part
  in the mining: it is never a positive nor a negative candidate, so the query's readable positives
  and negatives take its place (with every image readable the draws are the same as without the mask).

Distances come from a descriptor cache refreshed every ``refresh_every`` queries by the training
module; the miner itself is pure numpy and deterministic given its seed, the epoch and the query.

Under DDP every process holds a miner and mines only its share of the queries (which moves between
processes from epoch to epoch); :func:`sync_negative_cache` all-gathers the rows each step updated,
so that every process -- and the checkpoint rank 0 writes -- holds the whole negative cache, as a
single process would.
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

    def merge_cache_rows(self, queries: np.ndarray, rows: np.ndarray) -> None:
        """Write negative-cache ``rows`` ``(n, neg_cache_size)`` of ``queries`` ``(n,)`` (e.g. mined
        by other processes); a query listed twice gets its last row."""
        queries = np.asarray(queries, dtype=np.int64).reshape(-1)
        rows = np.asarray(rows, dtype=np.int64)
        if rows.shape != (len(queries), self.neg_cache.shape[1]):
            raise ValueError(f"negative cache rows of shape {rows.shape} for {len(queries)} queries do not "
                             f"match the cache's width {self.neg_cache.shape[1]}")
        if len(queries) and (queries.min() < 0 or queries.max() >= len(self.neg_cache)):
            raise ValueError(f"negative cache rows for queries outside [0, {len(self.neg_cache)})")
        self.neg_cache[queries] = rows

    # ----------------------------------------------------------------- mining
    def rng_for(self, epoch: int, query: int) -> np.random.Generator:
        """Per-(epoch, query) generator: the same draw whatever the batch order or process."""
        return np.random.default_rng([self.seed, int(epoch), int(query)])

    def sample_negatives(self, query: int, rng: np.random.Generator, db_valid: np.ndarray | None = None) -> np.ndarray:
        """Up to ``num_neg_samples`` random negatives of ``query``; only database images with
        ``db_valid`` True (default: all) are drawn from."""
        mask = negatives_mask(self.potential_positives[query], self.num_db)
        if db_valid is not None:
            mask = mask & db_valid
        pool = np.flatnonzero(mask)
        if len(pool) == 0:
            return pool
        n = min(self.num_neg_samples, len(pool))
        return rng.choice(pool, size=n, replace=False)

    def mine(self, query: int, q_desc: np.ndarray, db_desc: np.ndarray, epoch: int = 0,
             update_cache: bool = True, db_valid: np.ndarray | None = None) -> Triplet | None:
        """Mine one query against cached descriptors ``q_desc`` (D,) and ``db_desc`` (N, D).

        ``db_valid``: (N,) bool mask of the database images that have a descriptor (False: unreadable
        and skipped; their ``db_desc`` rows are ignored). Such an image is neither a positive nor a
        negative candidate, and never enters the negative cache. None (default): all are valid.
        """
        if db_valid is not None:
            db_valid = np.asarray(db_valid, dtype=bool).reshape(-1)
            if len(db_valid) != self.num_db:
                raise ValueError(f"db_valid has {len(db_valid)} entries for {self.num_db} database images")
        pos = self.positives[query]
        if db_valid is not None:
            pos = pos[db_valid[pos]]
        if len(pos) == 0:
            return None
        d_pos = np.sum((db_desc[pos] - q_desc) ** 2, axis=1)
        best = int(pos[int(np.argmin(d_pos))])
        d_best = float(d_pos.min())
        cached = self.neg_cache[query]
        cached = cached[cached >= 0]
        if db_valid is not None:
            cached = cached[db_valid[cached]]
        cand = np.unique(np.concatenate([self.sample_negatives(query, self.rng_for(epoch, query), db_valid),
                                         cached]))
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


# --------------------------------------------------------------------- DDP
def distributed_world_size() -> int:
    """Processes in the default ``torch.distributed`` group (1 when it is not initialised)."""
    import torch.distributed as dist

    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def all_gather_cache_rows(queries: np.ndarray, rows: np.ndarray, device=None) -> tuple[np.ndarray, np.ndarray]:
    """``(queries, rows)`` of every process of the default ``torch.distributed`` group, in rank
    order (each process's rows padded to the longest for the collective, padding dropped).

    ``device``: where the collective's tensors live (default: the current CUDA device under NCCL,
    else the CPU). Without an initialised group (or a single process), the inputs themselves.
    """
    import torch
    import torch.distributed as dist

    queries = np.asarray(queries, dtype=np.int64).reshape(-1)
    rows = np.asarray(rows, dtype=np.int64)
    if rows.ndim != 2 or len(rows) != len(queries):
        raise ValueError(f"all_gather_cache_rows: rows of shape {rows.shape} for {len(queries)} queries")
    world = distributed_world_size()
    if world == 1:
        return queries, rows
    if device is None:
        device = torch.device("cuda", torch.cuda.current_device()) if dist.get_backend() == "nccl" else "cpu"
    packed = torch.from_numpy(np.concatenate([queries[:, None], rows], axis=1)).to(device)
    n = torch.tensor([len(queries)], dtype=torch.int64, device=device)
    counts = [torch.zeros_like(n) for _ in range(world)]
    dist.all_gather(counts, n)
    counts = [int(c.item()) for c in counts]
    longest = max(counts)
    if longest == 0:
        return queries[:0], rows[:0]
    padded = torch.full((longest, packed.shape[1]), -1, dtype=torch.int64, device=device)
    padded[: len(queries)] = packed
    parts = [torch.empty_like(padded) for _ in range(world)]
    dist.all_gather(parts, padded)
    merged = torch.cat([p[:c] for p, c in zip(parts, counts)]).cpu().numpy()
    return merged[:, 0].copy(), merged[:, 1:].copy()


def sync_negative_cache(miner: TripletMiner, queries, device=None) -> None:
    """After each process mined its ``queries`` (a collective: every process calls it, with its own
    queries of the step), give every process the rows all of them updated. No-op without DDP."""
    if distributed_world_size() == 1:
        return
    queries = np.asarray(queries, dtype=np.int64).reshape(-1)
    q_all, rows_all = all_gather_cache_rows(queries, miner.neg_cache[queries], device=device)
    miner.merge_cache_rows(q_all, rows_all)
