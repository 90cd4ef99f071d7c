"""Exact search equals brute force; indexes."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from src.retrieval.search import build_index, exact_topk


def _brute(q, db, k):
    d = ((q[:, None, :].astype(np.float64) - db[None].astype(np.float64)) ** 2).sum(-1)
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(d, idx, 1), idx


@pytest.fixture
def data():
    rng = np.random.default_rng(0)
    return rng.standard_normal((53, 24)).astype(np.float32), rng.standard_normal((701, 24)).astype(np.float32)


@pytest.mark.parametrize("backend", ["auto", "torch", "numpy", "faiss"])
def test_exact_topk_equals_brute_force(data, backend):
    q, db = data
    wd, wi = _brute(q, db, 10)
    d, i = exact_topk(q, db, 10, backend=backend, q_block=16, db_block=100)  # ragged blocks
    assert d.dtype == np.float32 and i.dtype == np.int64 and d.shape == i.shape == (53, 10)
    np.testing.assert_array_equal(i, wi)
    np.testing.assert_allclose(d, wd, rtol=1e-4, atol=1e-4)
    assert (np.diff(d, axis=1) >= 0).all()


def test_exact_topk_inputs_ties_and_clipping(data):
    q, db = data
    d1, i1 = exact_topk(torch.from_numpy(q), torch.from_numpy(db).double(), 5)
    d2, i2 = exact_topk(q, db, 5)
    np.testing.assert_array_equal(i1, i2)
    # k > N is clipped; equal distances are ordered by database index
    dup = np.repeat(db[:3], 4, axis=0)  # rows 0..3 equal, 4..7 equal, ...
    for backend in ("torch", "numpy"):
        d, i = exact_topk(dup[[0]], dup, 50, backend=backend, db_block=5)
        assert i.shape == (1, 12)
        assert i[0, :4].tolist() == [0, 1, 2, 3] and abs(d[0, 0]) < 1e-4 and (d[0, :4] == d[0, 0]).all()
    with pytest.raises(ValueError):
        exact_topk(q, db[:, :5], 3)
    d, i = exact_topk(q[:0], db, 3)
    assert d.shape == (0, 3)


def test_build_index_kinds(data):
    q, db = data
    _, wi = _brute(q, db, 5)
    for kind in ("exact", "flat", "auto"):
        _, i = build_index(db, kind=kind).search(q, 5)
        np.testing.assert_array_equal(i, wi)
    ivf = build_index(db, kind="ivf", nlist=8, nprobe=8)  # probing every list = exact
    _, i = ivf.search(q, 5)
    np.testing.assert_array_equal(i, wi)
    hnsw = build_index(db, kind="hnsw", hnsw_m=16, ef_search=200)
    _, i = hnsw.search(q, 5)
    assert (i[:, 0] == wi[:, 0]).mean() > 0.9  # approximate, but nearly always right on 701 points
    with pytest.raises(ValueError):
        build_index(db, kind="lsh")


@pytest.mark.parametrize("backend", ["torch", "numpy", "faiss"])
def test_exact_topk_small_integer_descriptors_give_exact_distances_and_index_ordered_ties(backend):
    """Squared norms are summed, not sqrt'ed and squared back: exact distances, self-distance 0, and
    equal distances tie (ordered by database index) as in numpy/faiss."""
    rng = np.random.default_rng(276)
    q = rng.integers(0, 3, (40, 3)).astype(np.float32)
    db = rng.integers(0, 3, (30, 3)).astype(np.float32)  # many exact ties
    exact = ((q[:, None, :].astype(np.float64) - db[None]) ** 2).sum(-1)
    d, i = exact_topk(q, db, 8, backend=backend, q_block=16, db_block=7)
    np.testing.assert_array_equal(d, np.sort(exact, axis=1)[:, :8].astype(np.float32))
    np.testing.assert_array_equal(np.take_along_axis(exact, i, 1), d)
    if backend != "faiss":  # faiss's own tie order is not documented
        # returned items by distance, then by database index (which of the items tied at the k-th
        # distance come back depends on the blocks, as documented)
        assert ((np.diff(d, axis=1) > 0) | ((np.diff(d, axis=1) == 0) & (np.diff(i, axis=1) > 0))).all()
        # all of a small database returned: the full order is fixed (the reviewer's case)
        q1 = np.array([[2.0, 0, 1]], np.float32)
        db1 = np.array([[0, 2, 2], [2, 1, 1], [1, 0, 1], [2, 0, 0], [1, 1, 1], [2, 1, 1], [0, 1, 1], [0, 0, 0]],
                       np.float32)
        d1, i1 = exact_topk(q1, db1, 8, backend=backend)
        assert i1[0].tolist() == [1, 2, 3, 5, 4, 6, 7, 0] and d1[0].tolist() == [1, 1, 1, 1, 2, 5, 5, 9]
    x = np.array([[1.0] * 6, [3.0, 0, 0, 4, 0, 0]], np.float32)
    np.testing.assert_array_equal(exact_topk(x, x, 1, backend=backend)[0], np.zeros((2, 1), np.float32))
