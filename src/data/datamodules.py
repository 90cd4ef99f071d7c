"""Lightning data modules.

* :class:`VPRDataModule` -- place recognition (triplet fine-tuning): holds the
  :class:`~src.data.sources.PlaceSource` of each split, the NetVLAD-protocol miner for the training
  split, and the image datasets for descriptor extraction (mining cache, validation, test).
* :class:`ClassificationDataModule` -- scene classification (Places365 pretraining).
"""
from __future__ import annotations

from functools import cached_property
from typing import Any, Callable, Mapping, Sequence

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from src.data.images import ImageListDataset, check_on_error, collate_skip_none, make_transform
from src.data.sources import PlaceSource
from src.data.triplets import TripletMiner
from src.data.ground_truth import positives_within
from src.utils.errors import DataError

COLOUR_NORM_REMOVED = ("task.datamodule.colour_norm was removed (it normalised the data module's images only, "
                       "not those of src.evaluate / src.retrieve / src.localize): use input_norm={} instead, the "
                       "model's own per-image colour normalisation, saved in its checkpoint")


class _IndexDataset(Dataset):
    def __init__(self, indices: np.ndarray):
        self.indices = np.asarray(indices, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> int:
        return int(self.indices[i])


def _collate_indices(batch: list) -> torch.Tensor:
    return torch.as_tensor(batch, dtype=torch.long)


class ResumableBatchSampler(Sampler):
    """Shuffled batches of ``range(n)``: the order depends on ``(seed, epoch)`` only, and the
    position inside the epoch is part of the state, so a run resumed from a mid-epoch checkpoint
    sees exactly the batches the interrupted run had not seen yet.

    Lightning calls :meth:`set_epoch` before each epoch (through :attr:`sampler`) and saves/restores
    :meth:`state_dict` through the loader (:class:`_ResumableLoader`). A new epoch starts at its first
    batch, also after a resume from a checkpoint written at the previous epoch's last batch.
    """

    def __init__(self, n: int, batch_size: int, seed: int = 0):
        self.n, self.batch_size, self.seed = int(n), int(batch_size), int(seed)
        self.epoch, self.done, self._start = 0, 0, 0

    @property
    def sampler(self) -> "ResumableBatchSampler":
        """Itself: Lightning's epoch hook calls ``set_epoch`` on ``loader.sampler`` and on
        ``loader.batch_sampler.sampler`` only (``lightning.fabric.utilities.data._set_sampler_epoch``),
        never on the batch sampler; without this every epoch had epoch 0's order."""
        return self

    def set_epoch(self, epoch: int) -> None:
        if int(epoch) != self.epoch:
            self.epoch, self._start, self.done = int(epoch), 0, 0

    def __len__(self) -> int:
        return (self.n + self.batch_size - 1) // self.batch_size

    def __iter__(self):
        order = np.random.default_rng([self.seed, self.epoch]).permutation(self.n)
        start, self._start = self._start, 0
        self.done = start
        for b in range(start, len(self)):
            self.done = b + 1
            yield order[b * self.batch_size:(b + 1) * self.batch_size].tolist()

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "batches_done": self.done}

    def load_state_dict(self, state: dict) -> None:
        self.epoch, self._start = int(state["epoch"]), int(state["batches_done"])


class _ResumableLoader(DataLoader):
    """A DataLoader whose ``state_dict`` is its batch sampler's (Lightning's resumable-loader protocol)."""

    def state_dict(self) -> dict:
        return self.batch_sampler.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.batch_sampler.load_state_dict(state)


class VPRDataModule(L.LightningDataModule):
    """Place-recognition splits for triplet fine-tuning, validation and test.

    Parameters
    ----------
    sources : mapping split -> PlaceSource (``train`` needed for fitting; ``val``/``test`` optional).
    image_size : (H, W) every image is resized to, or None to keep the native size.
    batch_size : training queries per step (each brings 1 positive and up to ``num_negs`` negatives).
    eval_batch_size : images per batch for descriptor extraction.
    num_workers : DataLoader workers for extraction (training images are loaded by a thread pool).
    mining : keyword arguments of :class:`~src.data.triplets.TripletMiner`; ``pos_thr`` / ``neg_thr``
        default to the training split's own radii (``train_pos_thr`` = sqrt(nonTrivPosDistSqThr),
        ``pos_dist_thr`` = posDistThr), and a None value keeps that default.
    on_error_train / on_error_eval : "skip" or "raise" for unreadable images.
    max_train_queries : optional cap on the training queries (debugging).
    augment : options of :func:`src.data.augment.make_train_transform` for the triplet images
        (None = no augmentation).
    augment_target : ``"all"`` triplet images or only the ``"queries"`` (database kept as captured).
    colour_norm : removed (anything but None is an error): a per-image colour normalisation of the
        data module's images only was not applied by ``src.evaluate`` / ``src.retrieve`` /
        ``src.localize``; the model carries it instead (``input_norm``, :class:`~src.models.place_model.PlaceModel`).
    """

    def __init__(self, sources: Mapping[str, PlaceSource], image_size: Sequence[int] | None = (120, 160),
                 batch_size: int = 4, eval_batch_size: int = 32, num_workers: int = 0,
                 mining: Mapping[str, Any] | None = None, on_error_train: str = "skip",
                 on_error_eval: str = "raise", max_train_queries: int | None = None, seed: int = 0,
                 augment: Mapping[str, Any] | None = None, augment_target: str = "all",
                 colour_norm: Mapping[str, Any] | None = None):
        super().__init__()
        if colour_norm is not None:
            raise DataError(None, COLOUR_NORM_REMOVED)
        self.sources = dict(sources)
        self.image_size = tuple(image_size) if image_size is not None else None
        self.batch_size = int(batch_size)
        self.eval_batch_size = int(eval_batch_size)
        self.num_workers = int(num_workers)
        self.mining_kwargs = dict(mining or {})
        self.on_error_train = check_on_error(on_error_train, "task.datamodule.on_error_train")
        self.on_error_eval = check_on_error(on_error_eval, "task.datamodule.on_error_eval")
        self.max_train_queries = max_train_queries
        self.seed = int(seed)
        self._eval_positives: dict[str, list[np.ndarray]] = {}
        self._eval_transform = make_transform(self.image_size, train=False)
        self._train_transform = make_transform(self.image_size, train=True)
        if augment is not None:  # condition + framing augmentation of the triplet images (src.data.augment)
            from src.data.augment import make_train_transform

            from src.data.augment import AUGMENT_TARGETS

            if augment_target not in AUGMENT_TARGETS:
                raise ValueError(f"task.datamodule.augment_target must be one of {AUGMENT_TARGETS}, got {augment_target!r}")
            self._plain_train_transform = self._train_transform
            self._train_transform = make_train_transform(self.image_size, augment)
        self.augment_target = augment_target if augment is not None else "all"

    # ------------------------------------------------------------------ helpers
    def source(self, split: str) -> PlaceSource:
        if split not in self.sources or self.sources[split] is None:
            raise KeyError(f"data has no '{split}' split (available: {sorted(self.sources)})")
        return self.sources[split]

    @cached_property
    def miner(self) -> TripletMiner:
        src = self.source("train")
        kw = {"pos_thr": src.train_pos_thr, "neg_thr": src.pos_dist_thr, "seed": self.seed}
        kw.update({k: v for k, v in self.mining_kwargs.items() if v is not None})  # None: the split's radius
        if kw["neg_thr"] < kw["pos_thr"]:
            raise DataError(None, f"split {src.name!r}: mining.neg_thr={kw['neg_thr']} is below mining.pos_thr="
                                  f"{kw['pos_thr']} (null = the split's radius): a place cannot be both a "
                                  "positive and a negative")
        return TripletMiner(src.utm_db, src.utm_q, **kw)

    def train_queries(self) -> np.ndarray:
        q = self.miner.valid_queries
        if self.max_train_queries is not None:
            q = q[: int(self.max_train_queries)]
        return q

    def eval_positives(self, split: str) -> list[np.ndarray]:
        """Ground-truth positives (within posDistThr) of each query of ``split``; cached."""
        if split not in self._eval_positives:
            src = self.source(split)
            self._eval_positives[split] = positives_within(src.utm_db, src.utm_q, src.pos_dist_thr)
        return self._eval_positives[split]

    def image_dataset(self, paths: Sequence[str], train: bool = False, split: str | None = None) -> ImageListDataset:
        """Images of ``paths``: the training transform when ``train``; the corrupt-image policy of
        training (``on_error_train``) for anything read from the training split -- triplets, the
        mining cache, BatchNorm recalibration, the k-means init (``train`` or ``split="train"``) --
        else ``on_error_eval`` (validation, test)."""
        on_error = self.on_error_train if (train or split == "train") else self.on_error_eval
        if train and self.augment_target == "queries":
            from src.data.augment import QueryAugmentDataset

            return QueryAugmentDataset(list(paths), set(self.source("train").q_paths), self._train_transform,
                                       self._plain_train_transform, on_error=on_error)
        return ImageListDataset(list(paths), self._train_transform if train else self._eval_transform,
                                on_error=on_error)

    def split_dataloader(self, split: str) -> DataLoader:
        """All database then query images of ``split``, yielding ``(images, index)``."""
        src = self.source(split)
        ds = self.image_dataset(src.db_paths + src.q_paths, train=False, split=split)
        return DataLoader(ds, batch_size=self.eval_batch_size, shuffle=False, num_workers=self.num_workers,
                          collate_fn=collate_skip_none, persistent_workers=False)

    # ------------------------------------------------------------------ Lightning hooks
    def train_dataloader(self) -> DataLoader:
        queries = _IndexDataset(self.train_queries())
        trainer = getattr(self, "trainer", None)
        if trainer is not None and (trainer.world_size > 1 or trainer.overfit_batches):
            # DDP: Lightning shards it with a DistributedSampler; overfit_batches: Lightning re-samples it
            return DataLoader(queries, batch_size=self.batch_size, shuffle=True, num_workers=0,
                              collate_fn=_collate_indices)
        return _ResumableLoader(queries, batch_sampler=ResumableBatchSampler(len(queries), self.batch_size, self.seed),
                                num_workers=0, collate_fn=_collate_indices)

    def val_dataloader(self) -> DataLoader:
        return self.split_dataloader("val")

    def test_dataloader(self) -> DataLoader:
        return self.split_dataloader("test")

    def state_dict(self) -> dict:
        # under DDP every process holds the whole negative cache (FinetuneModule.mine all-gathers the
        # rows each step updated), so the rank-0 copy a checkpoint saves is complete
        return {"miner": self.miner.state_dict()} if "train" in self.sources else {}

    def load_state_dict(self, state_dict: dict) -> None:
        if "miner" in state_dict and "train" in self.sources:
            self.miner.load_state_dict(state_dict["miner"])


class ClassificationDataModule(L.LightningDataModule):
    """Scene classification (Places365 or the embedded city's scene set) for pretraining.

    ``dataset_factory(split, transform)`` builds a torch Dataset with a ``classes`` attribute for
    ``split`` in {"train", "val"}. Training images get a random resized crop, ``hflip`` and a
    ColorJitter of strength ``jitter``; ``augment`` (options of :mod:`src.data.augment`) adds the
    condition augmentation after them (:func:`~src.data.augment.make_train_transform`).
    """

    def __init__(self, dataset_factory: Callable[..., Dataset], image_size: Sequence[int] = (224, 224),
                 batch_size: int = 64, num_workers: int = 0, random_crop_scale: Sequence[float] | None = (0.35, 1.0),
                 hflip: bool = True, jitter: float = 0.2, augment: Mapping[str, Any] | None = None):
        super().__init__()
        self.dataset_factory = dataset_factory
        self.image_size = tuple(image_size)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.augment = {"random_crop_scale": None if random_crop_scale is None else tuple(random_crop_scale),
                        "hflip": bool(hflip), "jitter": float(jitter)}
        self.condition_augment = None if augment is None else dict(augment)  # src.data.augment options
        self._datasets: dict[str, Dataset] = {}

    def dataset(self, split: str) -> Dataset:
        if split not in self._datasets:
            tf = (make_transform(self.image_size, train=True, **self.augment) if split == "train"
                  else make_transform(self.image_size, train=False))
            if split == "train" and self.condition_augment is not None:
                from src.data.augment import make_train_transform

                opts = {"crop_scale": self.augment["random_crop_scale"], "crop_ratio": (0.75, 1.333)}
                tf = make_train_transform(self.image_size, {**opts, **self.condition_augment},
                                          hflip=self.augment["hflip"], jitter=self.augment["jitter"])
            self._datasets[split] = self.dataset_factory(split=split, transform=tf)
        return self._datasets[split]

    @property
    def num_classes(self) -> int:
        return len(self.dataset("train").classes)

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset("train"), batch_size=self.batch_size, shuffle=True,
                          num_workers=self.num_workers, drop_last=False)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.dataset("val"), batch_size=self.batch_size, shuffle=False,
                          num_workers=self.num_workers)
