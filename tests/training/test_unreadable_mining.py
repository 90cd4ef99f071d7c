"""Unreadable training images (``on_error_train=skip``) take no part in the mining (review images-10, bug 1).

Descriptors are unit length, so the zero row an unreadable image used to get sat at squared distance 1
from every query -- closer than most real negatives: it was mined as a hard negative for almost every
query and could be chosen as the positive (and the triplet then dropped). Now such a row is masked: never
a positive, never a negative, never in the negative cache; ``train/skipped_images`` counts distinct files.
"""
from __future__ import annotations

from functools import partial
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import src.training.finetune_module as fm
from src.data.triplets import TripletMiner

D = 8


def _world(n_q: int = 3):
    """Database every 5 m on a line; queries near x=1; unit-length descriptors far from the queries."""
    utm_db = np.stack([np.arange(0, 100, 5.0), np.zeros(20)], axis=1)
    utm_q = np.stack([np.full(n_q, 1.0), np.zeros(n_q)], axis=1)
    rng = np.random.default_rng(0)
    q_desc = np.zeros((n_q, D), np.float32)
    q_desc[:, 0] = 1.0
    db_desc = rng.normal(size=(20, D)).astype(np.float32)
    db_desc[:, 0] = -3.0  # d^2 to the queries ~ 2 (unit vectors pointing away)
    db_desc /= np.linalg.norm(db_desc, axis=1, keepdims=True)
    for i, c in ((1, 0.9), (2, 0.4)):  # positives (within 10 m of x=1: db 0, 1, 2): d^2 0.2 (best), 1.2
        db_desc[i] = 0.0
        db_desc[i, 0], db_desc[i, 1] = c, np.sqrt(1 - c * c)
    for i, c in ((9, 0.8), (12, 0.6)):  # two readable negatives violating d^2 < 1.2 + 0.1: d^2 0.4, 0.8
        db_desc[i] = 0.0
        db_desc[i, 0], db_desc[i, 1] = c, np.sqrt(1 - c * c)
    return utm_db, utm_q, q_desc, db_desc


def _miner(utm_db, utm_q):
    return TripletMiner(utm_db, utm_q, pos_thr=10, neg_thr=25, num_neg_samples=1000, num_negs=5, margin=0.1)


def test_masked_rows_are_neither_positive_nor_negative_nor_cached():
    utm_db, utm_q, q_desc, db_desc = _world()
    # unreadable: the best positive (1) and two negatives (7, 15), zero rows (what the cache holds for them)
    bad = [1, 7, 15]
    db = db_desc.copy()
    db[bad] = 0.0
    valid = np.ones(20, bool)
    valid[bad] = False
    miner = _miner(utm_db, utm_q)
    miner.neg_cache[0, :2] = [7, 9]  # an older cache row naming an unreadable image
    t = miner.mine(0, q_desc[0], db, db_valid=valid)
    assert t.positive == 2  # the readable positive takes the unreadable best one's place
    assert not set(t.negatives.tolist()) & set(bad)
    assert set(t.negatives.tolist()) == {9, 12}  # the readable violating negatives, hardest first
    assert t.negatives.tolist() == [9, 12]
    assert not set(miner.neg_cache[0].tolist()) & set(bad)
    # without the mask the zero rows (d^2 = 1 < 1.2) win (the bug): chosen as the positive and as hard negatives
    t_old = _miner(utm_db, utm_q).mine(0, q_desc[0], db)
    assert t_old.positive == 1 and {7, 15} <= set(t_old.negatives.tolist())


def test_no_readable_positive_gives_no_triplet():
    utm_db, utm_q, q_desc, db_desc = _world()
    valid = np.ones(20, bool)
    valid[[0, 1, 2]] = False
    miner = _miner(utm_db, utm_q)
    assert miner.mine(0, q_desc[0], db_desc, db_valid=valid) is None
    assert (miner.neg_cache[0] == -1).all()


def test_all_valid_mask_mines_exactly_as_without_it():
    utm_db, utm_q, q_desc, db_desc = _world()
    a, b = (TripletMiner(utm_db, utm_q, num_neg_samples=4, num_negs=3, margin=4.0, seed=5) for _ in range(2))
    for epoch in range(3):
        ta = a.mine(0, q_desc[0], db_desc, epoch=epoch)
        tb = b.mine(0, q_desc[0], db_desc, epoch=epoch, db_valid=np.ones(20, bool))
        assert ta.positive == tb.positive and ta.negatives.tolist() == tb.negatives.tolist()
    np.testing.assert_array_equal(a.neg_cache, b.neg_cache)
    with pytest.raises(ValueError, match="db_valid has 3 entries"):
        a.mine(0, q_desc[0], db_desc, db_valid=np.ones(3, bool))


def _module(monkeypatch, bad_db=(1, 7, 15), bad_q=(2,)):
    from src.models.place_model import build_place_model
    from src.training.losses import triplet_margin_sq
    from src.training.optim import make_optimizer
    from tests.training.test_finetune_groups import MODEL_CFG

    utm_db, utm_q, q_desc, db_desc = _world()
    src = SimpleNamespace(db_paths=[f"db{i}.jpg" for i in range(20)], q_paths=[f"q{i}.jpg" for i in range(3)])
    data = SimpleNamespace(source=lambda split: src, image_dataset=lambda paths, **kw: paths,
                           eval_batch_size=4, num_workers=0, seed=0)
    cache = np.concatenate([db_desc, q_desc]).astype(np.float32)
    ok = np.ones(len(cache), bool)
    ok[list(bad_db)] = False
    ok[[20 + q for q in bad_q]] = False
    cache[~ok] = np.nan  # what extract_descriptors leaves in a skipped image's row

    def extract(model, ds, **kw):
        assert kw.get("return_valid")
        return cache.copy(), ok.copy()

    monkeypatch.setattr(fm, "extract_descriptors", extract)
    model = build_place_model(MODEL_CFG["backbone"], MODEL_CFG["aggregator"])
    m = fm.FinetuneModule(model, MODEL_CFG, optimizer=lambda params: make_optimizer(params, name="sgd", lr=0.1),
                          loss=partial(triplet_margin_sq, margin=0.1), miner=_miner(utm_db, utm_q), data=data,
                          scheduler=None, bn_mode="train")
    return m, src


def test_module_mining_leaves_unreadable_rows_and_queries_out(monkeypatch):
    m, src = _module(monkeypatch)
    m.refresh_cache()
    assert m.skipped_train_images == 4  # 3 database images + 1 query, each once
    triplets = m.mine([0, 1, 2])
    assert [t.query for t in triplets] == [0, 1]  # query 2 is unreadable: not mined
    for t in triplets:
        assert t.positive == 2
        assert not set(t.negatives.tolist()) & {1, 7, 15}
    assert (m.miner.neg_cache[2] == -1).all()
    m.refresh_cache()  # the same files again: still 4 distinct images
    assert m.skipped_train_images == 4


@pytest.mark.filterwarnings("ignore:You are trying to")
def test_skipped_images_counts_distinct_files_not_skip_events(monkeypatch):
    # db1 is unreadable for the cache refresh; db9 is readable then, unreadable for the triplet loader
    m, src = _module(monkeypatch, bad_db=(1,), bad_q=())
    unreadable = "db9.jpg"

    class Loader:
        def load(self, paths):
            return [None if p == unreadable else torch.rand(3, 16, 16) for p in paths]

    m._loader = Loader()
    logged = {}
    monkeypatch.setattr(m, "log", lambda name, value, **kw: logged.__setitem__(name, value))
    for step in range(3):  # db9 is a negative of both queries in every step: 6 skip events, 1 image
        loss = m.training_step(torch.tensor([0, 1]), step)
        assert loss.requires_grad and logged["train/negatives_per_query"] == 1.0  # db12 is left
    assert m.skipped_train_images == 2  # db1 (cache) and db9 (loader), each once
    assert logged["train/skipped_images"] == 2.0
