"""Batched no-grad descriptor extraction used by mining refreshes, validation and evaluation."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Sequence

import torch


class ThreadedImageLoader:
    """Loads and transforms a list of image paths with a thread pool (decoders release the GIL).

    Used for the triplets of a training step: mining decides *which* images are needed inside the
    step, so they cannot come from a DataLoader worker that ran ahead.
    """

    def __init__(self, dataset_factory: Callable[[Sequence[str]], torch.utils.data.Dataset], threads: int = 2):
        self.dataset_factory = dataset_factory
        self.threads = max(1, int(threads))
        self._pool: ThreadPoolExecutor | None = None

    def load(self, paths: Sequence[str]) -> list[torch.Tensor | None]:
        """Images of ``paths`` in order; ``None`` for an image a skipping dataset could not read."""
        ds = self.dataset_factory(list(paths))
        if self.threads == 1:
            items = [ds[i] for i in range(len(ds))]
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.threads)
            items = list(self._pool.map(ds.__getitem__, range(len(ds))))
        return [None if it is None else (it[0] if isinstance(it, (tuple, list)) else it) for it in items]

    def __getstate__(self):  # the pool cannot be pickled (ddp_spawn); it is recreated lazily
        state = self.__dict__.copy()
        state["_pool"] = None
        return state


@torch.no_grad()
def extract(model: torch.nn.Module, loader: torch.utils.data.DataLoader, num_items: int,
            device: torch.device | str, channels_last: bool = False, progress: str | None = None) -> torch.Tensor:
    """Run ``model`` in eval mode over ``loader`` (yielding ``(images, index)``); return (num_items, D) on CPU.

    The model's train/eval mode is restored afterwards.
    """
    was_training = model.training
    model.eval()
    out: torch.Tensor | None = None
    it = loader
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(loader, desc=progress, leave=False, dynamic_ncols=True)
    try:
        for batch in it:
            if batch is None:  # every image of the batch was unreadable (skip mode)
                continue
            images, index = batch
            if isinstance(images, list):
                raise RuntimeError("images of different sizes in one batch: set an image_size")
            images = images.to(device, non_blocking=True)
            if channels_last:
                images = images.contiguous(memory_format=torch.channels_last)
            d = model(images).float().cpu()
            if out is None:
                out = torch.zeros(num_items, d.shape[1], dtype=torch.float32)
            out[index.long()] = d
    finally:
        model.train(was_training)
    if out is None:
        raise RuntimeError("descriptor extraction saw no images")
    return out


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
            model.backbone(images)
    finally:
        for b, m in zip(bns, momenta):
            b.momentum = m
        model.train(was_training)
    return len(bns)
