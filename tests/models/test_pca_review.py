"""PCA-whitening on a rank-deficient database (duplicate descriptors): absent components get zero
weight instead of rounding noise divided by ~0 (which gave inf weights and wrong retrieval)."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from src.models.pca import PCAWhitening
from src.retrieval.evaluation import fit_pca_whitening


def _duplicated(rng, n_unique: int, reps: int, dim: int) -> tuple[np.ndarray, np.ndarray]:
    u = rng.normal(size=(n_unique, dim)).astype(np.float32)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.concatenate([u] * reps)


def _svd_reference(x: np.ndarray, k: int, eps: float = 1e-6) -> np.ndarray:
    """Rows of the whitening matrix from an SVD in float64, components beyond the rank dropped."""
    xc = x.astype(np.float64) - x.astype(np.float64).mean(0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    r = min(k, int((s > 1e-6 * s[0]).sum()))
    var = s[:r] ** 2 / (len(x) - 1)
    return vt[:r] / np.sqrt(var + eps * var[0])[:, None]


@pytest.mark.parametrize("n_unique,reps,dim,k", [(60, 2, 300, 99),   # Gram route (n < in_dim)
                                                 (20, 5, 400, 30),   # Gram route
                                                 (60, 2, 100, 99),   # covariance route
                                                 (20, 5, 60, 30)])   # covariance route
def test_rank_deficient_fit_zero_weights_and_retrieval(n_unique, reps, dim, k):
    rng = np.random.default_rng(0)
    u, x = _duplicated(rng, n_unique, reps, dim)
    rank = n_unique - 1  # after centring
    with pytest.warns(RuntimeWarning, match=f"span only {rank} of out_dim={k}") as rec:
        pca = PCAWhitening(dim, k).fit(x)
    assert len([w for w in rec if issubclass(w.category, RuntimeWarning)]) == 1
    proj = pca.proj.double().numpy()
    assert np.isfinite(proj).all()
    assert not proj[rank:].any()  # absent components: zero weight
    # the informative rows equal the SVD reference (up to sign)
    ref = _svd_reference(x, k)
    assert ref.shape[0] == rank
    signs = np.sign((proj[:rank] * ref).sum(1))
    np.testing.assert_allclose(proj[:rank] * signs[:, None], ref, rtol=1e-3, atol=1e-4)
    # queries near database rows retrieve them
    q = u[:10] + 0.05 * rng.normal(size=(10, dim)).astype(np.float32)
    with torch.no_grad():
        yq, yd = pca(torch.from_numpy(q)), pca(torch.from_numpy(u))
    assert torch.isfinite(yq).all() and torch.isfinite(yd).all()
    np.testing.assert_allclose(yd.norm(dim=1).numpy(), 1.0, rtol=1e-5)
    assert ((yq @ yd.T).argmax(1).numpy() == np.arange(10)).all()


def test_default_dim_with_duplicates_through_fit_pca_whitening():
    # the evaluation helper's default dim (n - 1) exceeds the rank when rows repeat
    rng = np.random.default_rng(0)
    u, _ = _duplicated(rng, 60, 1, 300)
    x = np.concatenate([u, u[:40]])  # 100 rows, rank 59 after centring
    with pytest.warns(RuntimeWarning, match="span only 59 of out_dim=99"):
        pca = fit_pca_whitening(x)
    assert torch.isfinite(pca.proj).all() and float(pca.proj.abs().max()) < 100
    q = u[:10] + 0.05 * rng.normal(size=(10, 300)).astype(np.float32)
    with torch.no_grad():
        top1 = (pca(torch.from_numpy(q)) @ pca(torch.from_numpy(x)).T).argmax(1).numpy()
    assert ((top1 % 60) == np.arange(10)).all()  # row i or its duplicate 60 + i


def test_all_identical_descriptors_give_zero_output_not_nan():
    x = np.tile(np.random.default_rng(1).normal(size=(1, 50)).astype(np.float32), (30, 1))
    with pytest.warns(RuntimeWarning, match="span only 0 of out_dim=5"):
        pca = PCAWhitening(50, 5).fit(x)
    assert not pca.proj.any()
    with torch.no_grad():
        assert torch.isfinite(pca(torch.from_numpy(x[:2]) + 1.0)).all()


@pytest.mark.parametrize("n,d,k", [(60, 200, 10), (120, 300, 119), (300, 40, 10), (500, 100, 100)])
def test_full_rank_fit_unchanged_and_silent(n, d, k):
    rng = np.random.default_rng(3)
    x = (rng.normal(size=(n, d)) * np.linspace(3, 0.5, d)).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pca = PCAWhitening(d, k).fit(x)
    proj = pca.proj.double().numpy()
    assert np.all(np.abs(proj).sum(1) > 0)
    ref = _svd_reference(x, k)
    assert ref.shape[0] == k
    signs = np.sign((proj * ref).sum(1))
    np.testing.assert_allclose(proj * signs[:, None], ref, rtol=2e-3, atol=1e-4)
