"""NetVLAD-protocol mining on a hand-built case."""
import numpy as np

from src.data.triplets import TripletMiner


def _world():
    # database on a line every 5 m; one query at x=0
    utm_db = np.stack([np.arange(0, 100, 5.0), np.zeros(20)], axis=1)
    utm_q = np.array([[1.0, 0.0]])
    return utm_db, utm_q


def test_positives_negatives_and_hardest_violating():
    utm_db, utm_q = _world()
    miner = TripletMiner(utm_db, utm_q, pos_thr=10, neg_thr=25, num_neg_samples=1000, num_negs=3, margin=0.1)
    # positives within 10 m of x=1: db at 0, 5, 10 ; potential positives within 25 m: 0..25 (6 of them)
    assert miner.positives[0].tolist() == [0, 1, 2]
    assert sorted(miner.potential_positives[0].tolist()) == [0, 1, 2, 3, 4, 5]
    d = 4
    q_desc = np.zeros(d, np.float32)
    db_desc = np.ones((20, d), np.float32)  # far from the query: d^2 = 4
    db_desc[2] = [0.2, 0, 0, 0]  # best positive, d^2 = 0.04
    db_desc[1] = [0.5, 0, 0, 0]
    # negatives (index >= 6): make 5 of them violating (d^2 < 0.04 + 0.1) with a known order
    for idx, v in zip([9, 7, 15, 12, 19], [0.1, 0.2, 0.25, 0.3, 0.35]):
        db_desc[idx] = [v, 0, 0, 0]
    db_desc[4] = [0.0, 0, 0, 0]  # inside 25 m: never a negative even though it is the closest
    t = miner.mine(0, q_desc, db_desc)
    assert t.positive == 2
    assert t.negatives.tolist() == [9, 7, 15]        # 3 hardest violating, hardest first
    assert miner.neg_cache[0, :3].tolist() == [9, 7, 15]


def test_no_violation_returns_none_and_cache_is_used():
    utm_db, utm_q = _world()
    miner = TripletMiner(utm_db, utm_q, num_neg_samples=2, num_negs=2, margin=0.1, seed=3)
    q_desc = np.zeros(2, np.float32)
    db_desc = np.full((20, 2), 5.0, np.float32)
    db_desc[0] = 0.0
    assert miner.mine(0, q_desc, db_desc) is None
    # a violating negative that only the cache knows about is still found with 2 random samples
    miner.neg_cache[0, 0] = 17
    db_desc[17] = [0.01, 0.0]
    found = [miner.mine(0, q_desc, db_desc, epoch=e, update_cache=False) for e in range(5)]
    assert all(t is not None and 17 in t.negatives for t in found)


def test_deterministic_per_epoch_and_query():
    utm_db, utm_q = _world()
    a = TripletMiner(utm_db, utm_q, num_neg_samples=5, seed=1)
    b = TripletMiner(utm_db, utm_q, num_neg_samples=5, seed=1)
    assert np.array_equal(a.sample_negatives(0, a.rng_for(2, 0)), b.sample_negatives(0, b.rng_for(2, 0)))
    assert not np.array_equal(a.sample_negatives(0, a.rng_for(2, 0)), a.sample_negatives(0, a.rng_for(3, 0)))
    assert set(a.sample_negatives(0, a.rng_for(0, 0))).isdisjoint(a.potential_positives[0])


def test_queries_without_positive_are_dropped():
    utm_db, _ = _world()
    utm_q = np.array([[1.0, 0.0], [1.0, 500.0]])
    miner = TripletMiner(utm_db, utm_q)
    assert miner.valid_queries.tolist() == [0]
