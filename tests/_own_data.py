"""Helpers for the "your own data" tests: a tiny descriptor checkpoint built without training.

A small MSGC-NetVLAD with seeded random weights whose NetVLAD layer is k-means-initialised on
images of a database (the project's "untrained" model, as in the demo's first row), saved in the
checkpoint contract of :func:`src.models.place_model.load_place_model`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch

BACKBONE = {"_target_": "src.models.backbones.build_backbone", "name": "msgc", "pretrained": False,
            "weights": None, "init_from": None, "trainable_from": None,
            "stem_channels": [8, 16, 16], "widths": [16, 24, 32, 32], "strides": [1, 2, 1, 2],
            "expansions": 2, "groups": 4, "dilations": [1, 2, 3]}
AGGREGATOR = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 8, "dim": None}


def write_tiny_checkpoint(path: Path, init_images: Sequence[str], image_size=(48, 64), seed: int = 0) -> Path:
    from torch.utils.data import DataLoader

    from src.data.images import ImageListDataset, make_transform
    from src.models import netvlad_init
    from src.models.place_model import build_place_model

    torch.manual_seed(seed)
    model = build_place_model(BACKBONE, AGGREGATOR).eval()
    loader = DataLoader(ImageListDataset(list(init_images), make_transform(image_size)), batch_size=32)
    desc = netvlad_init.sample_local_descriptors(model.backbone, loader, 4000, len(init_images), seed)
    model.aggregator.init_from_centroids(netvlad_init.kmeans_centroids(desc, int(model.aggregator.num_clusters), seed=seed), desc)
    ckpt = {"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()},
            "hyper_parameters": {"model_cfg": {"backbone": BACKBONE, "aggregator": AGGREGATOR}}}
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, path)
    return path
