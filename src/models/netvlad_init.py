"""vladv1 initialisation of NetVLAD: descriptor sampling, k-means, cached centroids.

Protocol (NetVLAD paper / code): run the backbone over ``num_images`` random training
database images, L2-normalise the local features along channels, sample
``num_descriptors / num_images`` positions per image (``num_descriptors`` in total, 50,000 from
500 images by default), run k-means (``faiss.Kmeans``) and initialise the layer with
:meth:`src.models.netvlad.NetVLAD.init_from_centroids`.
"""
from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Iterable

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from src.utils.errors import DataError
from src.utils.io import atomic_path

log = logging.getLogger(__name__)


def sample_image_indices(n: int, num_images: int, seed: int) -> np.ndarray:
    """The sorted dataset items the init runs on: ``num_images`` of ``n`` at random (seeded), or all."""
    if n <= num_images:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=num_images, replace=False))


def _subset_loader(dataloader: Iterable, num_images: int, seed: int) -> Iterable:
    """A loader over ``num_images`` random dataset items (same batch size/collate/workers)."""
    ds = getattr(dataloader, "dataset", None)
    if ds is None or not hasattr(ds, "__len__") or len(ds) <= num_images:
        return dataloader
    from torch.utils.data import DataLoader, Subset

    idx = sample_image_indices(len(ds), num_images, seed)
    return DataLoader(Subset(ds, idx.tolist()), batch_size=getattr(dataloader, "batch_size", None) or 1,
                      shuffle=False, num_workers=getattr(dataloader, "num_workers", 0),
                      collate_fn=getattr(dataloader, "collate_fn", None))


@torch.no_grad()
def sample_local_descriptors(backbone: nn.Module, dataloader: Iterable, num_descriptors: int = 50000,
                             num_images: int = 500, seed: int = 0) -> np.ndarray:
    """Sample L2-normalised local descriptors of the backbone over training images.

    Parameters
    ----------
    backbone : nn.Module
        Feature extractor ``(B, 3, H, W) -> (B, D, h, w)`` (run in eval mode, restored after).
    dataloader : iterable
        Yields ``(images, idx)`` batches (or bare image tensors). When it has a ``dataset`` larger
        than ``num_images``, a random (seeded) subset of ``num_images`` items is used.
    num_descriptors : int
        Total descriptors returned (fewer if the images have fewer positions).
    num_images : int
        Images used; ``ceil(num_descriptors / num_images)`` positions are drawn per image,
        without replacement.
    seed : int
        Seeds the image subset and the positions.

    Returns
    -------
    np.ndarray
        ``(n, D)`` float32, unit rows.
    """
    if num_descriptors <= 0 or num_images <= 0:
        raise ValueError("sample_local_descriptors: num_descriptors and num_images must be positive")
    per_image = math.ceil(num_descriptors / num_images)
    rng = np.random.default_rng(seed)
    was_training = backbone.training
    backbone.eval()
    try:
        p = next(backbone.parameters(), None)
        device = p.device if p is not None else torch.device("cpu")
        out: list[np.ndarray] = []
        seen = 0
        for batch in _subset_loader(dataloader, num_images, seed):
            if batch is None:  # every image of the batch was unreadable (on_error=skip)
                continue
            images = batch[0] if isinstance(batch, (list, tuple)) else batch
            feats = F.normalize(backbone(images.to(device)), p=2, dim=1)  # (B, D, h, w)
            b, d = feats.shape[:2]
            feats = feats.flatten(2).transpose(1, 2).cpu().numpy()  # (B, hw, D)
            for i in range(b):
                if seen >= num_images:
                    break
                hw = feats.shape[1]
                pick = rng.choice(hw, size=min(per_image, hw), replace=False)
                out.append(feats[i, pick])
                seen += 1
            if seen >= num_images:
                break
    finally:
        backbone.train(was_training)
    if not out:
        raise ValueError("sample_local_descriptors: the dataloader yielded no images")
    desc = np.concatenate(out, axis=0)[:num_descriptors]
    return np.ascontiguousarray(desc, dtype=np.float32)


def kmeans_centroids(descriptors: np.ndarray, num_clusters: int, seed: int = 0, niter: int = 100,
                     max_points_per_centroid: int = 1000) -> np.ndarray:
    """k-means centroids (``faiss.Kmeans``), deterministic for a given seed.

    Parameters
    ----------
    descriptors : (n, D) array
        Local descriptors (L2-normalised by :func:`sample_local_descriptors`).
    num_clusters : int
        ``K``; needs ``n >= K``.
    seed, niter : int
        faiss k-means seed and iterations.
    max_points_per_centroid : int
        faiss sub-sampling bound (the default of 1000 keeps all 50,000 points for K=64).

    Returns
    -------
    np.ndarray
        ``(K, D)`` float32 centroids.
    """
    import faiss

    x = np.ascontiguousarray(descriptors, dtype=np.float32)
    if x.ndim != 2 or len(x) < num_clusters:
        raise ValueError(f"kmeans_centroids: need at least {num_clusters} descriptors of shape (n, D), "
                         f"got {x.shape}")
    finite = np.isfinite(x).all(axis=1)
    if not finite.all():
        raise DataError(None, f"NetVLAD init: {int((~finite).sum())} of {len(x)} local descriptors of the "
                              f"backbone are not finite (NaN/inf), so k-means cannot run; the backbone or its "
                              f"pretraining checkpoint is degenerate (pretrain longer or at a larger image size)")
    km = faiss.Kmeans(x.shape[1], int(num_clusters), niter=int(niter), verbose=False, seed=int(seed),
                      max_points_per_centroid=int(max_points_per_centroid), gpu=False)
    km.train(x)
    return np.ascontiguousarray(km.centroids, dtype=np.float32).reshape(num_clusters, x.shape[1])


def cached_init(aggregator: nn.Module, backbone: nn.Module, dataloader: Iterable, cache_path: str | Path | None,
                num_descriptors: int = 50000, num_images: int = 500, seed: int = 0, niter: int = 100) -> float:
    """vladv1-initialise ``aggregator`` from a centroid cache, computing it when absent.

    The cache is an ``.npz`` with ``centroids (K, D)``, ``alpha`` and the sampling settings,
    written atomically (``cache_path=None``: computed, not cached). A cache whose shape does not fit
    the layer raises :class:`DataError` (delete it to recompute), and so do fewer sampled descriptors
    than clusters. Returns the ``alpha`` used.
    """
    path = None if cache_path is None else Path(cache_path)
    k, d = int(aggregator.num_clusters), int(aggregator.dim)
    if path is not None and path.is_file():
        try:
            with np.load(path) as z:
                centroids, alpha = np.asarray(z["centroids"], dtype=np.float32), float(z["alpha"])
        except Exception as exc:  # noqa: BLE001
            raise DataError(path, f"unreadable NetVLAD centroid cache ({type(exc).__name__}); delete it "
                                  f"to recompute") from exc
        if centroids.shape != (k, d):
            raise DataError(path, f"cached centroids have shape {centroids.shape}, layer needs ({k}, {d}); "
                                  f"delete the cache to recompute")
        return aggregator.init_from_centroids(centroids, alpha=alpha)
    desc = sample_local_descriptors(backbone, dataloader, num_descriptors, num_images, seed)
    if len(desc) < k:  # too few asked for, or few images with few feature-map positions each (image size)
        fix = (f"raise task.netvlad_init.num_descriptors to >= {k}" if num_descriptors < k else
               "raise task.netvlad_init.num_images, or task.image_size for more positions per image")
        raise DataError(None, f"NetVLAD init: {len(desc)} local descriptors (task.netvlad_init.num_descriptors="
                              f"{num_descriptors} from at most {num_images} training image(s), each giving at most "
                              f"its feature map's positions) are fewer than the {k} clusters of "
                              f"aggregator.num_clusters that k-means needs; {fix}")
    if len(desc) < num_descriptors:  # small feature maps: each image gives only its h*w positions
        log.warning("NetVLAD init: k-means on %d local descriptors, not the %d of task.netvlad_init.num_descriptors "
                    "(%d image(s), each giving at most its feature map's positions); raise "
                    "task.netvlad_init.num_images to reach it", len(desc), num_descriptors, num_images)
    centroids = kmeans_centroids(desc, k, seed=seed, niter=niter)
    alpha = aggregator.init_from_centroids(centroids, desc)
    if path is None:
        return alpha
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, centroids=centroids, alpha=np.float64(alpha), num_descriptors=len(desc),
                 num_images=num_images, seed=seed, niter=niter)
    return alpha
