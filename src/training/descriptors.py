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
