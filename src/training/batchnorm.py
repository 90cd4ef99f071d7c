"""BatchNorm recalibration: running statistics re-estimated on training images (no gradients)."""
from __future__ import annotations

import torch


@torch.no_grad()
def recalibrate_batchnorm(model: torch.nn.Module, dm, num_images: int = 256, seed=0,
                          device: torch.device | str = "cpu", channels_last: bool = False,
                          query_frac: float = 0.5) -> int:
    """Re-estimate the running statistics of ``model.backbone``'s trainable BatchNorm layers.

    A cumulative average (``momentum=None``) over ``num_images`` random images of ``dm``'s training
    split -- a share ``query_frac`` of them training queries (other conditions: night, sunset), the
    rest database images -- in no-grad mode; layers whose parameters are frozen keep their
    statistics. The model's train/eval mode is restored. Returns the number of layers recalibrated.
    """
    import numpy as np

    from src.data.images import collate_skip_none

    bns = [m for m in model.backbone.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)
           and m.track_running_stats and any(p.requires_grad for p in m.parameters())]
    if not bns:
        return 0
    src = dm.source("train")
    rng = np.random.default_rng(seed)
    if not 0.0 <= float(query_frac) <= 1.0:
        raise ValueError(f"query_frac must lie in [0, 1], got {query_frac}")
    n_q = min(int(round(float(query_frac) * int(num_images))), len(src.q_paths))
    n_db = min(int(num_images) - n_q, len(src.db_paths))
    paths = [src.db_paths[i] for i in rng.choice(len(src.db_paths), size=n_db, replace=False)]
    paths += [src.q_paths[i] for i in rng.choice(len(src.q_paths), size=n_q, replace=False)]
    paths = [paths[i] for i in rng.permutation(len(paths))]
    ds = dm.image_dataset(paths, train=False, split="train")
    loader = torch.utils.data.DataLoader(ds, batch_size=dm.eval_batch_size, shuffle=False,
                                         num_workers=dm.num_workers, collate_fn=collate_skip_none)
    was_training = model.training
    momenta = [b.momentum for b in bns]
    model.eval()
    for b in bns:
        b.reset_running_stats()
        b.momentum = None
        b.train()
    try:
        for batch in loader:
            if batch is None:
                continue
            images = batch[0].to(device)
            if channels_last:
                images = images.contiguous(memory_format=torch.channels_last)
            (model.features if hasattr(model, "features") else model.backbone)(images)  # input_norm first
    finally:
        for b, m in zip(bns, momenta):
            b.momentum = m
        model.train(was_training)
    return len(bns)
