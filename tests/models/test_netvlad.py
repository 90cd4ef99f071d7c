"""NetVLAD layer, vladv1 initialisation (sampling, k-means, alpha, cache) and PCA-whitening."""
from __future__ import annotations

import logging
import math

import numpy as np
import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset

from src.models import netvlad_init
from src.models.netvlad import NetVLAD, vladv1_alpha
from src.models.pca import PCAWhitening
from src.utils.errors import DataError


def naive_netvlad(layer: NetVLAD, x: torch.Tensor) -> torch.Tensor:
    """Textbook residual form, one cluster and one position at a time."""
    x = F.normalize(x, dim=1)
    b, d, h, w = x.shape
    feats = x.flatten(2)  # (B, D, N)
    logits = torch.einsum("kd,bdn->bkn", layer.conv.weight[:, :, 0, 0], feats) + layer.conv.bias[None, :, None]
    a = logits.softmax(dim=1)
    out = torch.zeros(b, layer.num_clusters, d)
    for k in range(layer.num_clusters):
        resid = feats - layer.centroids[k][None, :, None]  # (B, D, N)
        out[:, k] = (resid * a[:, k:k + 1]).sum(-1)
    out = F.normalize(out, dim=2).reshape(b, -1)
    return F.normalize(out, dim=1)


def test_shape_unit_norm_and_matches_residual_form():
    torch.manual_seed(0)
    layer = NetVLAD(num_clusters=8, dim=16)
    with torch.no_grad():
        layer.conv.bias.normal_()
    x = torch.randn(3, 16, 5, 6)
    y = layer(x)
    assert y.shape == (3, 8 * 16) and layer.output_dim == 128
    assert torch.allclose(y.norm(dim=1), torch.ones(3), atol=1e-5)
    assert torch.allclose(y, naive_netvlad(layer, x), atol=1e-5)
    # intra-normalisation: every cluster block of the un-normalised-by-total vector has equal norm
    blocks = y.reshape(3, 8, 16).norm(dim=2)
    assert torch.allclose(blocks, torch.full_like(blocks, 1 / math.sqrt(8)), atol=1e-5)


def test_input_normalisation_makes_scale_invariant():
    layer = NetVLAD(num_clusters=4, dim=8)
    x = torch.randn(2, 8, 3, 3)
    assert torch.allclose(layer(x), layer(x * 7.5), atol=1e-5)


def test_dim_required():
    with pytest.raises(ValueError, match="dim"):
        NetVLAD(64, None)


def test_vladv1_alpha_matches_definition():
    rng = np.random.default_rng(1)
    c = rng.normal(size=(5, 6)).astype(np.float32)
    cn = c / np.linalg.norm(c, axis=1, keepdims=True)
    x = rng.normal(size=(40, 6)).astype(np.float32)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    dots = np.sort(x @ cn.T, axis=1)[:, ::-1]
    assert vladv1_alpha(cn, x) == pytest.approx(-math.log(0.01) / np.mean(dots[:, 0] - dots[:, 1]), rel=1e-5)


def test_init_from_centroids_sets_vladv1_parameters():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(4, 8)).astype(np.float32)
    x = rng.normal(size=(100, 8)).astype(np.float32)
    layer = NetVLAD(4, 8)
    alpha = layer.init_from_centroids(c, x)
    cn = c / np.linalg.norm(c, axis=1, keepdims=True)
    assert alpha == pytest.approx(vladv1_alpha(cn, x))
    assert np.allclose(layer.centroids.detach().numpy(), c)
    assert np.allclose(layer.conv.weight[:, :, 0, 0].detach().numpy(), alpha * cn, atol=1e-5)
    assert torch.all(layer.conv.bias == 0)
    with pytest.raises(ValueError, match="shape"):
        layer.init_from_centroids(c[:3], x)


class _Images(Dataset):
    def __init__(self, n: int = 12, size: int = 32):
        g = torch.Generator().manual_seed(0)
        self.x = torch.randn(n, 3, size, size, generator=g)

    def __len__(self) -> int:
        return len(self.x)

    def __getitem__(self, i: int):
        return self.x[i], i


def _backbone() -> nn.Module:
    torch.manual_seed(0)
    return nn.Sequential(nn.Conv2d(3, 16, 3, stride=2, padding=1), nn.ReLU(), nn.Conv2d(16, 16, 3, padding=1))


def test_sampling_and_kmeans_deterministic_from_seed_and_change_layer():
    bb = _backbone()
    loader = DataLoader(_Images(), batch_size=4)
    d1 = netvlad_init.sample_local_descriptors(bb, loader, num_descriptors=600, num_images=8, seed=0)
    d2 = netvlad_init.sample_local_descriptors(bb, loader, num_descriptors=600, num_images=8, seed=0)
    d3 = netvlad_init.sample_local_descriptors(bb, loader, num_descriptors=600, num_images=8, seed=1)
    assert d1.shape == (600, 16) and d1.dtype == np.float32
    assert np.allclose(np.linalg.norm(d1, axis=1), 1, atol=1e-5)
    assert np.array_equal(d1, d2) and not np.array_equal(d1, d3)

    c1 = netvlad_init.kmeans_centroids(d1, 8, seed=0, niter=20)
    c2 = netvlad_init.kmeans_centroids(d1, 8, seed=0, niter=20)
    c3 = netvlad_init.kmeans_centroids(d1, 8, seed=5, niter=20)
    assert c1.shape == (8, 16)
    assert np.array_equal(c1, c2) and not np.allclose(c1, c3)

    layer = NetVLAD(8, 16)
    before = layer.conv.weight.detach().clone(), layer.centroids.detach().clone()
    layer.init_from_centroids(c1, d1)
    assert not torch.allclose(before[0], layer.conv.weight) and not torch.allclose(before[1], layer.centroids)
    # assignment of a training descriptor concentrates on its nearest centroid after the init
    logits = torch.from_numpy(d1[:50]) @ layer.conv.weight[:, :, 0, 0].detach().T
    assert float(logits.softmax(1).max(1).values.mean()) > 0.5


def test_cached_init_writes_then_reuses(tmp_path):
    bb = _backbone()
    loader = DataLoader(_Images(), batch_size=4)
    cache = tmp_path / "cache" / "netvlad_centroids.npz"
    a = NetVLAD(8, 16)
    alpha = netvlad_init.cached_init(a, bb, loader, cache, num_descriptors=400, num_images=8, niter=10)
    assert cache.is_file()
    b = NetVLAD(8, 16)
    b_alpha = netvlad_init.cached_init(b, bb, [], cache)  # empty loader: must come from the cache
    assert b_alpha == pytest.approx(alpha)
    assert torch.allclose(a.centroids, b.centroids) and torch.allclose(a.conv.weight, b.conv.weight)
    with pytest.raises(DataError, match="shape"):
        netvlad_init.cached_init(NetVLAD(4, 16), bb, [], cache)
    cache.write_bytes(b"junk")
    with pytest.raises(DataError, match="unreadable"):
        netvlad_init.cached_init(NetVLAD(8, 16), bb, [], cache)


def test_non_finite_descriptors_are_one_line_error_not_a_faiss_traceback():
    x = np.random.default_rng(0).normal(size=(64, 16)).astype(np.float32)
    x[5, 3] = np.nan
    x[9, 0] = np.inf
    with pytest.raises(DataError, match=r"2 of 64 local descriptors .* not finite") as info:
        netvlad_init.kmeans_centroids(x, 8, niter=2)
    assert "\n" not in str(info.value)
    assert netvlad_init.kmeans_centroids(np.nan_to_num(x, posinf=0.0), 8, niter=2).shape == (8, 16)


def test_pca_whitening_fit_and_forward():
    rng = np.random.default_rng(0)
    base = rng.normal(size=(200, 50)) @ rng.normal(size=(50, 300))  # rank 50 in 300-D
    pca = PCAWhitening(300, 20)
    with pytest.raises(RuntimeError, match="fit"):
        pca(torch.zeros(1, 300))
    pca.fit(base.astype(np.float32))
    y = pca(torch.from_numpy(base.astype(np.float32)))
    assert y.shape == (200, 20)
    assert torch.allclose(y.norm(dim=1), torch.ones(200), atol=1e-5)
    # whitened (before normalisation) components are decorrelated with unit variance
    z = (torch.from_numpy(base).float() - pca.mean) @ pca.proj.T
    cov = np.cov(z.numpy().T)
    assert np.allclose(np.diag(cov), 1, atol=1e-2)
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 1e-2
    with pytest.raises(ValueError, match="more than out_dim"):
        PCAWhitening(300, 250).fit(base)


def _reference_whitening(x: np.ndarray, k: int, eps: float = 1e-6) -> np.ndarray:
    xc = x - x.mean(0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    var = s[:k] ** 2 / (len(x) - 1)
    return vt[:k] / np.sqrt(var + eps * var[0])[:, None]


@pytest.mark.parametrize("n,d", [(60, 200), (300, 40)])  # Gram path (n < d) and covariance path
def test_pca_projection_matches_svd_reference(n, d):
    rng = np.random.default_rng(3)
    x = rng.normal(size=(n, d)) * np.linspace(3, 0.5, d)  # distinct variances
    pca = PCAWhitening(d, 10).fit(x)
    ref = _reference_whitening(x, 10)
    proj = pca.proj.double().numpy()
    signs = np.sign((proj * ref).sum(1))
    assert np.allclose(proj * signs[:, None], ref, rtol=1e-3, atol=1e-5)


def test_cached_init_warns_when_feature_maps_give_fewer_descriptors_than_asked(caplog):
    """Review 9: with small feature maps (each image gives only its h*w positions) k-means ran on a
    fraction of task.netvlad_init.num_descriptors without a word."""
    bb = _backbone()
    loader = DataLoader(_Images(), batch_size=4)
    with torch.no_grad():
        hw = int(np.prod(bb(torch.zeros(1, 3, 32, 32)).shape[2:]))  # positions per image
    asked = 8 * hw * 4  # four times what 8 images can give
    with caplog.at_level(logging.WARNING, logger="src.models.netvlad_init"):
        netvlad_init.cached_init(NetVLAD(8, 16), bb, loader, None, num_descriptors=asked, num_images=8, niter=5)
    msg = " ".join(r.getMessage() for r in caplog.records)
    assert f"k-means on {8 * hw} local descriptors, not the {asked}" in msg
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="src.models.netvlad_init"):
        netvlad_init.cached_init(NetVLAD(8, 16), bb, loader, None, num_descriptors=8 * hw // 2, num_images=8, niter=5)
    assert not caplog.records
