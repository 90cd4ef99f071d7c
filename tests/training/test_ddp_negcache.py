"""DDP: every process holds the whole negative cache (the rows each step mined are all-gathered) and
the cache refresh counts the queries of all processes."""
from __future__ import annotations

import os
from functools import partial
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from src.data.triplets import TripletMiner, all_gather_cache_rows, distributed_world_size, sync_negative_cache

# (the processes of the gloo test import this file: Lightning and the model come in through the `fm`
# fixture only, so that they start quickly)

WORLD = 2
BATCH = 4
EPOCHS = 3
KW = dict(pos_thr=10, neg_thr=25, num_neg_samples=40, num_negs=5, margin=0.1, seed=0)


def _problem():
    rng = np.random.default_rng(0)
    utm_db = rng.uniform(0, 300, (500, 2))
    utm_q = rng.uniform(0, 300, (80, 2))
    dbd = rng.normal(size=(500, 8))
    dbd /= np.linalg.norm(dbd, axis=1, keepdims=True)
    qd = rng.normal(size=(80, 8))
    qd /= np.linalg.norm(qd, axis=1, keepdims=True)
    miner = TripletMiner(utm_db, utm_q, **KW)
    valid = miner.valid_queries[: len(miner.valid_queries) // WORLD * WORLD]  # no DistributedSampler padding
    return miner, qd, dbd, valid


def _worker(rank: int, world: int, out: str) -> None:
    import torch.distributed as dist
    from torch.utils.data.distributed import DistributedSampler

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{out}/rendezvous", rank=rank, world_size=world)
    try:
        res = {"world": np.array(distributed_world_size())}
        # unequal lengths (0, 3 and 5 rows): padded for the collective, padding dropped
        for name, n in (("g0", [3, 0]), ("g1", [0, 5])):
            q = np.arange(n[rank]) + 10 * rank
            q_all, r_all = all_gather_cache_rows(q, np.stack([q, -q], 1) if len(q) else np.zeros((0, 2)))
            res[name + "_q"], res[name + "_r"] = q_all, r_all
        miner, qd, dbd, valid = _problem()
        seen_q, seen_rows = [], []
        for epoch in range(EPOCHS):
            sampler = DistributedSampler(range(len(valid)), num_replicas=world, rank=rank, shuffle=True, seed=0)
            sampler.set_epoch(epoch)
            mine = [int(valid[i]) for i in sampler]
            for b in range(0, len(mine), BATCH):
                batch = mine[b:b + BATCH]
                for q in batch:  # the row each query is mined with
                    seen_q.append(q)
                    seen_rows.append(miner.neg_cache[q].copy())
                    miner.mine(q, qd[q], dbd, epoch=epoch)
                sync_negative_cache(miner, batch)
            res[f"cache{epoch}"] = miner.neg_cache.copy()
        res["seen_q"], res["seen_rows"] = np.array(seen_q), np.array(seen_rows)
        np.savez(os.path.join(out, f"rank{rank}.npz"), **res)
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_process_gloo_group_every_rank_holds_the_single_process_cache(tmp_path):
    torch.multiprocessing.spawn(_worker, args=(WORLD, str(tmp_path)), nprocs=WORLD, join=True)
    ranks = [dict(np.load(tmp_path / f"rank{r}.npz")) for r in range(WORLD)]
    assert all(int(r["world"]) == WORLD for r in ranks)
    for r in ranks:
        assert r["g0_q"].tolist() == [0, 1, 2] and r["g0_r"].tolist() == [[0, 0], [1, -1], [2, -2]]
        assert r["g1_q"].tolist() == [10, 11, 12, 13, 14] and r["g1_r"][:, 1].tolist() == [-10, -11, -12, -13, -14]
    # the single-process run: every valid query once per epoch (the row depends on the query's own
    # previous row only, so the order does not matter)
    single, qd, dbd, valid = _problem()
    expected_rows = {}
    for epoch in range(EPOCHS):
        for q in valid:
            expected_rows[(epoch, int(q))] = single.neg_cache[q].copy()
            single.mine(int(q), qd[q], dbd, epoch=epoch)
        assert (single.neg_cache[valid] >= 0).any()
        for r in ranks:  # every rank (and so rank 0's checkpoint) holds the whole cache
            np.testing.assert_array_equal(r[f"cache{epoch}"], single.neg_cache)
    # and each query was mined with the row a single process uses, whichever rank mined it
    for r in ranks:
        per_epoch = len(r["seen_q"]) // EPOCHS
        for i, (q, row) in enumerate(zip(r["seen_q"], r["seen_rows"])):
            np.testing.assert_array_equal(row, expected_rows[(i // per_epoch, int(q))])


def test_merge_cache_rows_writes_the_rows_of_other_processes():
    miner, qd, dbd, valid = _problem()
    other, _, _, _ = _problem()
    for q in valid[:6]:
        other.mine(int(q), qd[q], dbd, epoch=0)
    assert (other.neg_cache[valid[:6]] >= 0).any()
    miner.merge_cache_rows(valid[:6], other.neg_cache[valid[:6]])
    np.testing.assert_array_equal(miner.neg_cache, other.neg_cache)
    # a query listed twice (same step on two ranks) gets its last row
    miner.merge_cache_rows([3, 3], np.array([[1] * 10, [2] * 10]))
    assert miner.neg_cache[3].tolist() == [2] * 10
    miner.merge_cache_rows([], np.zeros((0, 10), dtype=np.int64))  # a rank with nothing to share
    with pytest.raises(ValueError, match="width 10"):
        miner.merge_cache_rows([1], np.zeros((1, 4)))
    with pytest.raises(ValueError, match="outside"):
        miner.merge_cache_rows([80], np.zeros((1, 10)))


def test_without_process_group_the_gather_and_sync_are_no_ops():
    assert distributed_world_size() == 1
    q, rows = all_gather_cache_rows(np.array([4, 2]), np.array([[1, 2], [3, 4]]))
    assert q.tolist() == [4, 2] and rows.tolist() == [[1, 2], [3, 4]]
    miner, _, _, _ = _problem()
    before = miner.neg_cache.copy()
    sync_negative_cache(miner, [0, 1])
    np.testing.assert_array_equal(miner.neg_cache, before)


@pytest.fixture(scope="module")
def fm():
    import src.training.finetune_module as fm

    return fm


def _module(fm, miner, qd, dbd):
    from src.models.place_model import build_place_model
    from src.training.losses import triplet_margin_sq
    from src.training.optim import make_optimizer
    from tests.training.test_finetune_groups import MODEL_CFG

    model = build_place_model(MODEL_CFG["backbone"], MODEL_CFG["aggregator"])
    data = SimpleNamespace(source=lambda split: SimpleNamespace(db_paths=[""] * len(dbd)))
    m = fm.FinetuneModule(model, MODEL_CFG, optimizer=lambda params: make_optimizer(params, name="sgd", lr=0.1),
                       loss=partial(triplet_margin_sq, margin=0.1), miner=miner, data=data, scheduler=None,
                       refresh_every=1000)
    m._cache = np.concatenate([dbd, qd]).astype(np.float32)
    return m


def test_finetune_mine_shares_the_rows_it_mined(monkeypatch, fm):
    miner, qd, dbd, valid = _problem()
    m = _module(fm, miner, qd, dbd)
    calls = []
    monkeypatch.setattr(fm, "sync_negative_cache",
                        lambda mnr, queries: calls.append((mnr, list(queries), mnr.neg_cache.copy())))
    queries = [int(q) for q in valid[:4]]
    m.mine(queries)
    assert len(calls) == 1 and calls[0][0] is miner and calls[0][1] == queries
    # called after mining: the rows it shares are the mined ones
    ref, _, _, _ = _problem()
    for q in queries:
        ref.mine(q, qd[q].astype(np.float32), dbd.astype(np.float32), epoch=0)
    np.testing.assert_array_equal(calls[0][2], ref.neg_cache)


@pytest.mark.filterwarnings("ignore:You are trying to")
@pytest.mark.parametrize("world", [1, WORLD])
def test_refresh_counts_the_queries_of_all_processes(monkeypatch, fm, world):
    miner, qd, dbd, valid = _problem()
    m = _module(fm, miner, qd, dbd)
    monkeypatch.setattr(fm, "distributed_world_size", lambda: world)
    monkeypatch.setattr(m, "mine", lambda queries: [])
    for _ in range(3):
        m.training_step(torch.tensor([int(q) for q in valid[:BATCH]]), 0)
    assert m._since_refresh == 3 * BATCH * world
