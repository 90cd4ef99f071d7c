"""NetVLAD vladv1 initialisation before fine-tuning, cached per backbone weights and dataset.

k-means (faiss) on L2-normalised local descriptors sampled from the training database sets the
cluster centres and alpha (:func:`src.models.netvlad_init.cached_init` does the work). The result
depends on the backbone's weights and architecture, so the cache key hashes the backbone state dict
and its structure (:func:`src.retrieval.index.architecture_fingerprint`: MSGC strides / dilations change
the features but no weight's shape) together with the dataset, the sampled images, the image size and
the sampling settings; a second run with the same inputs loads the cache.

Only an aggregator with clusters has this initialisation (``num_clusters``, ``dim`` and
``init_from_centroids``: NetVLAD); for another one (e.g. GeM pooling, a ``conf/aggregator/`` of a user)
it is skipped with one note (:func:`has_kmeans_init`), not an error.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from src.data.images import collate_skip_none
from src.models import netvlad_init
from src.retrieval.index import architecture_fingerprint


def weights_fingerprint(module: torch.nn.Module) -> str:
    h = hashlib.sha1()
    for name, t in sorted(module.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def has_kmeans_init(aggregator: torch.nn.Module) -> bool:
    """Whether ``aggregator`` has the k-means (vladv1) initialisation: clusters (``num_clusters``, ``dim``)
    and ``init_from_centroids``, as :class:`~src.models.netvlad.NetVLAD` has."""
    return (callable(getattr(aggregator, "init_from_centroids", None)) and hasattr(aggregator, "num_clusters")
            and hasattr(aggregator, "dim"))


def skip_note(aggregator: torch.nn.Module) -> str:
    """The one line saying that the k-means init is skipped for ``aggregator``."""
    return (f"[note] netvlad k-means init skipped: the aggregator {type(aggregator).__name__} has no clusters "
            "(no num_clusters / init_from_centroids); task.netvlad_init applies to NetVLAD only")


def init_netvlad(model: torch.nn.Module, dm, num_descriptors: int = 50000, num_images: int = 500,
                 cache_dir: str | Path | None = None, seed: int = 0, dataset_name: str = "data",
                 backbone_name: str = "backbone") -> dict[str, Any]:
    """Initialise ``model.aggregator`` from the training database of ``dm``; returns a small report.

    An aggregator without clusters (:func:`has_kmeans_init` false, e.g. GeM) is left as it is, with one
    note; the report is then ``{"skipped": <the note>}``."""
    if not has_kmeans_init(model.aggregator):
        note = skip_note(model.aggregator)
        print(note, flush=True)
        return {"skipped": note}
    src = dm.source("train")
    n_img = min(int(num_images), len(src.db_paths))
    loader = DataLoader(dm.image_dataset(src.db_paths, train=False, split="train"), batch_size=dm.eval_batch_size,
                        shuffle=False, num_workers=dm.num_workers, collate_fn=collate_skip_none)
    # the sampled images themselves (paths, sizes, modification times): a regenerated or replaced
    # dataset with the same number of images gets a new cache entry
    files = hashlib.sha1()
    for i in netvlad_init.sample_image_indices(len(src.db_paths), n_img, int(seed)):
        p = Path(src.db_paths[i])
        st = p.stat() if p.exists() else None
        files.update(f"{p}|{st.st_size if st else -1}|{st.st_mtime_ns if st else -1}".encode())
    key = {"backbone": backbone_name, "images": files.hexdigest()[:16], "weights": weights_fingerprint(model.backbone),
           "architecture": architecture_fingerprint(model.backbone),
           "dataset": dataset_name, "num_db": len(src.db_paths), "image_size": list(dm.image_size or []),
           "num_clusters": int(model.aggregator.num_clusters), "num_descriptors": int(num_descriptors),
           "num_images": n_img, "seed": int(seed)}
    if getattr(model, "input_norm", None) is not None:  # so do the model's own normalised inputs
        key["input_norm"] = {k: v.tolist() for k, v in model.input_norm.state_dict().items()}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    cache_path = None
    if cache_dir is not None:
        cache_path = Path(cache_dir) / "netvlad_init" / f"{backbone_name}_{dataset_name}_{digest}.npz"
    was_training = model.training
    model.eval()
    try:
        alpha = netvlad_init.cached_init(model.aggregator, model.feature_extractor(), loader, cache_path=cache_path,
                                         num_descriptors=int(num_descriptors), num_images=n_img, seed=int(seed))
    finally:
        model.train(was_training)
    return {"cache_path": str(cache_path) if cache_path else None, "key": key, "alpha": float(alpha)}
