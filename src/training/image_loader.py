"""Thread-pool image loading for the triplets of a training step."""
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
        """Images of ``paths`` in order; ``None`` for an image a skipping dataset could not read.

        Random transforms (training augmentation) draw from a generator of the image's own, seeded
        from torch's global generator here, in the calling thread and in index order
        (:func:`src.data.augment.seeded_draws`): the same seed gives the same images whatever the
        number of threads and their scheduling.
        """
        from src.data.augment import draws_seeded, seeded_draws

        ds = self.dataset_factory(list(paths))
        if draws_seeded(ds):
            seeds = torch.randint(0, 2**63 - 1, (len(ds),), dtype=torch.int64).tolist()

            def item(i: int):
                with seeded_draws(seeds[i]):
                    return ds[i]
        else:  # deterministic transforms: torch's global generator is left untouched
            item = ds.__getitem__

        if self.threads == 1:
            items = [item(i) for i in range(len(ds))]
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.threads)
            items = list(self._pool.map(item, range(len(ds))))
        return [None if it is None else (it[0] if isinstance(it, (tuple, list)) else it) for it in items]

    def __getstate__(self):  # the pool cannot be pickled (ddp_spawn); it is recreated lazily
        state = self.__dict__.copy()
        state["_pool"] = None
        return state
