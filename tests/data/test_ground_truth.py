"""KD-tree ground truth against brute force (small random data and the real Pitts30k-test geometry)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from src.data.ground_truth import correct_by_distance, correct_matrix, negatives_mask, positives_within

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "vpr"


def _brute(db, q, r):
    d = np.sqrt(((q[:, None, :] - db[None, :, :]) ** 2).sum(-1))
    out = []
    for row in d:
        idx = np.flatnonzero(row <= r)
        out.append(idx[np.lexsort((idx, row[idx]))])
    return out, d


def test_positives_match_brute_force_sorted_by_distance():
    rng = np.random.default_rng(0)
    db = rng.uniform(0, 200, (400, 2))
    db[10] = db[11] = [50.0, 50.0]  # duplicate position: tie broken by index
    q = rng.uniform(0, 200, (60, 2))
    q[0] = [53.0, 54.0]  # exactly 5 m from both
    for r in (5.0, 10.0, 25.0):
        got, dists = positives_within(db, q, r, return_distances=True)
        want, d = _brute(db, q, r)
        assert len(got) == len(q)
        for i, (g, w) in enumerate(zip(got, want)):
            np.testing.assert_array_equal(g, w)
            np.testing.assert_allclose(dists[i], d[i, w])
    p0 = positives_within(db, q, 5.0)[0].tolist()  # inclusive at exactly r, ties by index
    assert p0[-2:] == [10, 11]
    unsorted = positives_within(db, q, 25.0, sort=False)
    assert all(np.array_equal(a, np.sort(b)) for a, b in zip(unsorted, want))


def test_train_potential_and_negatives():
    db = np.stack([np.arange(0, 100, 5.0), np.zeros(20)], axis=1)
    q = np.array([[1.0, 0.0]])
    assert positives_within(db, q, 10.0)[0].tolist() == [0, 1, 2]  # within 10 m, nearest first
    pot = positives_within(db, q, 25.0, sort=False)[0]
    assert sorted(pot.tolist()) == [0, 1, 2, 3, 4, 5]
    mask = negatives_mask(pot, 20)
    assert mask.sum() == 14 and not mask[:6].any()


def test_correct_matrix_and_by_distance_agree():
    rng = np.random.default_rng(1)
    db, q = rng.uniform(0, 100, (300, 2)), rng.uniform(0, 100, (40, 2))
    pred = rng.integers(0, 300, (40, 7))
    pred[0, 3] = -1
    pos = positives_within(db, q, 25.0)
    a, b = correct_matrix(pred, pos), correct_by_distance(pred, db, q, 25.0)
    np.testing.assert_array_equal(a, b)
    assert not a[0, 3]
    want = np.sqrt(((db[np.maximum(pred, 0)] - q[:, None]) ** 2).sum(-1)) <= 25
    np.testing.assert_array_equal(a, want & (pred >= 0))


def test_real_pitts30k_geometry_matches_brute_force():
    f = SHARED / "pitts30k_test_gt.npz"
    if not f.is_file():
        pytest.skip("../shared/data/vpr/pitts30k_test_gt.npz not available")
    gt = np.load(f)
    db, q, thr = gt["utmDb"], gt["utmQ"], float(gt["posDistThr"])
    assert db.shape == (10000, 2) and q.shape == (6816, 2) and thr == 25.0
    pos = positives_within(db, q, thr)
    assert len(pos) == 6816
    sub = np.random.default_rng(0).choice(len(q), 300, replace=False)
    want, _ = _brute(db, q[sub], thr)
    for i, w in zip(sub, want):
        np.testing.assert_array_equal(pos[i], w)
    counts = np.array([len(p) for p in pos])
    assert counts.min() >= 1  # every Pitts30k-test query has a positive within 25 m


def test_positions_in_the_files_2_by_n_layout_are_rejected_not_regrouped():
    from src.data.dbstruct import DbStruct
    from src.data.ground_truth import as_positions
    from src.data.sources import PlaceSource

    xy = np.array([[100.0, 0.0], [200.0, 0.0], [300.0, 0.0]])
    np.testing.assert_array_equal(as_positions(xy), xy)
    np.testing.assert_array_equal(as_positions([5.0, 6.0]), [[5.0, 6.0]])
    assert as_positions(np.zeros(0)).shape == (0, 2)
    with pytest.raises(ValueError, match=r"\(N, 2\).*transpose"):
        positives_within(xy.T, xy, 10.0)
    with pytest.raises(ValueError, match="utm_db"):
        PlaceSource("x", ["a", "b", "c"], [], xy.T, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="DbStruct.utm_db"):
        DbStruct("test", ["a", "b", "c"], xy.T, [], np.zeros((0, 2)))
