"""Triplet fine-tuning of a place-recognition model under the NetVLAD protocol.

Per training step: the batch is a set of training-query indices; each query is mined against
the descriptor cache (best positive + hardest violating negatives, see :mod:`src.data.triplets`),
its images are loaded by a thread pool, and the paper's eq. 7 loss (margin 0.1 on squared
distances) is applied. The cache (descriptors of every training database image and query) is
recomputed by batched no-grad inference at the start of each epoch and then every
``refresh_every`` queries, exactly at those counts (mining happens inside the step, so no loader
can run ahead of a refresh). Under DDP the count is over all processes' queries and the miner's
negative cache is all-gathered after each step's mining (:func:`src.data.triplets.sync_negative_cache`).

BatchNorm: a triplet batch is far from i.i.d. (a query, its positive and its negatives all come
from one neighbourhood), so batch statistics leak which images belong together and the loss can
fall while retrieval in inference mode does not improve. With ``bn_mode="recalibrate"`` (default)
BatchNorm layers run on their running statistics during the triplet steps, and those statistics
are re-estimated (cumulative average, no gradients) on ``bn_images`` random training images (a
share ``bn_query_frac`` of them queries, the rest database images) at every cache refresh -- the
same moments as the descriptors used for mining.
``bn_mode="train"`` keeps standard batch-statistics BatchNorm.

Validation and test extract the split's descriptors in the loop (all-gathered under DDP) and score
them with :func:`src.retrieval.evaluation.evaluate_descriptors` -- the function ``python -m
src.evaluate`` uses: exact search, Tokyo 12-cutout NMS where the split has panoramas, Recall@N
overall and per query condition (``val/night/R@1``).

Composition: the network (a :class:`~src.models.place_model.PlaceModel`), the loss and the miner
come in as objects (built from config by :mod:`src.training.stages`); ``model_cfg`` is saved as a
hyperparameter so that checkpoints stay self-describing
(:func:`~src.models.place_model.load_place_model`). The images come from ``data``, an object with
the :class:`PlaceData` interface (a :class:`~src.data.datamodules.VPRDataModule` has it); the module
never reads ``trainer.datamodule``.
"""
from __future__ import annotations

import inspect
import math
import time
from typing import Any, Callable, Mapping, Protocol, Sequence

import lightning as L
import numpy as np
import torch
from lightning.pytorch.trainer.states import TrainerFn

from src.data.triplets import Triplet, distributed_world_size, sync_negative_cache
from src.retrieval.evaluation import evaluate_descriptors, extract_descriptors
from src.training.batchnorm import recalibrate_batchnorm
from src.training.image_loader import ThreadedImageLoader


class PlaceData(Protocol):
    """What :class:`FinetuneModule` reads its images from (:class:`~src.data.datamodules.VPRDataModule`)."""

    eval_batch_size: int
    num_workers: int

    def source(self, split: str) -> Any: ...  # the PlaceSource of a split

    def image_dataset(self, paths: Sequence[str], train: bool = False, split: str | None = None) -> Any: ...


class FinetuneModule(L.LightningModule):
    """LightningModule for triplet fine-tuning.

    Parameters
    ----------
    model : the network (PlaceModel: backbone + aggregator).
    model_cfg : {"backbone": cfg, "aggregator": cfg} of ``model`` -- saved in the checkpoint so that
        :func:`src.models.place_model.load_place_model` can rebuild the network.
    optimizer, scheduler : partials (Hydra ``_partial_: true``) taking params / optimizer. A scheduler
        factory that takes ``total_steps`` (``make_scheduler(name="cosine")``, ``OneCycleLR``) gets the
        run's optimiser-step count and is stepped per optimiser step.
    scheduler_interval : ``"epoch"`` or ``"step"``: how Lightning steps the schedule; None (default):
        the scheduler's own ``interval`` attribute (:func:`~src.training.optim.make_scheduler`), else
        ``"step"`` for a schedule given ``total_steps``, else ``"epoch"``.
    loss : ``loss(q, p, negatives, neg_counts) -> scalar`` (eq. 7: margin on squared distances).
    miner : the training split's :class:`~src.data.triplets.TripletMiner` (``mine(q, q_desc, db_desc, epoch)``).
    data : the splits' images (:class:`PlaceData`).
    refresh_every : queries between descriptor-cache refreshes (NetVLAD: 1000).
    loader_threads : threads decoding the images of a training step.
    recall_ns : N of the logged Recall@N.
    log_images : log a top-5 retrieval grid and the recall curve to TensorBoard at test time.
    aggregator_lr_mult : learning rate of the aggregator (NetVLAD) and PCA parameters relative to
        the backbone's (two optimiser parameter groups; 1 = one learning rate).
    """

    def __init__(self, model: torch.nn.Module, model_cfg: Mapping[str, Any], optimizer: Callable, loss: Callable,
                 miner: Any = None, data: PlaceData | None = None, scheduler: Callable | None = None,
                 refresh_every: int = 1000, loader_threads: int = 2,
                 recall_ns: Sequence[int] = (1, 5, 10, 20, 25), log_images: bool = True,
                 channels_last: bool = False, scheduler_interval: str | None = None, bn_mode: str = "recalibrate",
                 bn_images: int = 256, bn_query_frac: float = 0.5, aggregator_lr_mult: float = 1.0):
        super().__init__()
        if bn_mode not in ("recalibrate", "train"):
            raise ValueError(f"bn_mode must be 'recalibrate' or 'train', got {bn_mode!r}")
        if scheduler_interval not in (None, "epoch", "step"):
            raise ValueError(f"scheduler_interval must be 'epoch', 'step' or null, got {scheduler_interval!r}")
        # objects are not saved (model_cfg describes the network): checkpoints stay loadable with weights_only=True
        self.save_hyperparameters(logger=False, ignore=["model", "optimizer", "loss", "miner", "data", "scheduler"])
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        self.model = model
        self.criterion, self.miner, self.place_data = loss, miner, data
        self.refresh_every = int(refresh_every)
        self.recall_ns = tuple(int(n) for n in recall_ns)
        self._cache: np.ndarray | None = None  # descriptors of the training database, then queries
        self._cache_valid: np.ndarray | None = None  # rows of _cache with a descriptor (False: unreadable, skipped)
        self._since_refresh = 0
        self._refresh_seconds: list[float] = []
        self._unreadable_train: set[str] = set()  # distinct unreadable training images (skip mode)
        self._n_refresh = 0
        self._loader: ThreadedImageLoader | None = None
        self._eval_buffers: dict[str, dict[str, torch.Tensor]] = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)

    @property
    def skipped_train_images(self) -> int:
        """Distinct training images (database and queries) found unreadable and skipped by this process
        (``on_error_train=skip``) -- by a mining-cache refresh or the triplet loader; each file counts
        once however often it is read (not the number of skip events). Logged as ``train/skipped_images``,
        so that it agrees with the training files in the run's ``skipped_images`` report (metrics.json)."""
        return len(self._unreadable_train)

    # ------------------------------------------------------------------ setup
    @property
    def dm(self) -> PlaceData:
        if self.place_data is None:
            raise ValueError("FinetuneModule(data=...) is needed: the splits' images (e.g. a VPRDataModule)")
        return self.place_data

    def _image_loader(self) -> ThreadedImageLoader:
        if self._loader is None:
            dm = self.dm
            self._loader = ThreadedImageLoader(lambda paths: dm.image_dataset(paths, train=True),
                                               threads=int(self.hparams.loader_threads))
        return self._loader

    def setup(self, stage: str) -> None:
        if self.hparams.channels_last:  # weights in the images' memory format (no per-call conversion)
            self.model.to(memory_format=torch.channels_last)

    # ------------------------------------------------------------------ mining cache
    def _batchnorms(self) -> list[torch.nn.modules.batchnorm._BatchNorm]:
        return [m for m in self.model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]

    def recalibrate_batchnorm(self) -> None:
        """Re-estimate BatchNorm running statistics on random training images (database and queries),
        drawn from the run's seed (the data module's, ``seed=``), the epoch and the refresh count."""
        seed = [int(getattr(self.dm, "seed", 0)), self.current_epoch, self._n_refresh]
        recalibrate_batchnorm(self.model, self.dm, int(self.hparams.bn_images), seed, self.device,
                              channels_last=bool(self.hparams.channels_last),
                              query_frac=float(self.hparams.bn_query_frac))
        if self.model.training:
            self._bn_inference_mode()

    def _bn_inference_mode(self) -> None:
        if self.hparams.bn_mode == "recalibrate":
            for b in self._batchnorms():
                b.eval()

    def refresh_cache(self) -> None:
        """Recompute descriptors of every training database image and query (no grad, eval mode), in
        full precision: the refresh inside a training step (and its replay after a resume) runs under the
        precision plugin's autocast (``trainer.precision=bf16-mixed`` / ``16-mixed``), the one at an
        epoch start does not, and both must give the same cache (and BatchNorm statistics)."""
        with torch.autocast(self.device.type, enabled=False):
            self._refresh_cache()

    def _refresh_cache(self) -> None:
        dm = self.dm
        src = dm.source("train")
        t0 = time.perf_counter()
        # the weights this cache (and the BN statistics) come from: a checkpoint saves them, so that a
        # run resumed mid-epoch rebuilds exactly this cache (src.training.checkpointing)
        self._refresh_weights = {k: v.detach().to("cpu", copy=True) for k, v in self.model.state_dict().items()}
        if self.hparams.bn_mode == "recalibrate":
            self.recalibrate_batchnorm()
        self._n_refresh += 1
        cache, ok = extract_descriptors(self.model, dm.image_dataset(src.db_paths + src.q_paths, split="train"),
                                        batch_size=dm.eval_batch_size, device=self.device,
                                        num_workers=dm.num_workers, desc="mining cache", return_valid=True,
                                        channels_last=bool(self.hparams.channels_last))
        # an unreadable image (skip mode) has no descriptor: mine() keeps its row out of the mining (_cache_valid).
        # The zeros below only replace extract_descriptors' NaN and are never used as a descriptor: a zero row
        # sits at squared distance 1 from every unit-length query, closer than most real negatives, and would be
        # mined as a hard negative -- or chosen as the positive -- almost everywhere
        cache[~ok] = 0.0
        paths = src.db_paths + src.q_paths
        self._unreadable_train.update(paths[i] for i in np.flatnonzero(~ok))
        self._cache, self._cache_valid = cache, ok
        self._since_refresh = 0
        self._refresh_seconds.append(time.perf_counter() - t0)

    def on_train_epoch_start(self) -> None:
        pending, self._resume_refresh = getattr(self, "_resume_refresh", None), None
        if pending is not None and int(pending["epoch"]) == self.current_epoch:
            self._replay_refresh(pending)  # resumed mid-epoch: the cache of the interrupted run
        else:
            self.refresh_cache()

    def _replay_refresh(self, state: dict) -> None:
        current = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        self.model.load_state_dict(state["weights"])
        self._n_refresh = int(state["n_refresh"]) - 1
        self.refresh_cache()
        self.model.load_state_dict(current)
        self._since_refresh = int(state["since_refresh"])

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        # the refresh counter seeds the BatchNorm recalibration images: a run resumed from an epoch-end
        # checkpoint must go on counting, or its next recalibration draws other images than the uninterrupted run
        checkpoint["n_refresh"] = int(self._n_refresh)
        trainer = self._trainer
        # a full checkpoint of the fit (last.ckpt, also when written after a mid-epoch validation); not the
        # weights-only best checkpoints
        if (trainer is None or getattr(self, "_refresh_weights", None) is None or trainer.state.fn != TrainerFn.FITTING
                or "optimizer_states" not in checkpoint):
            return
        done = trainer.fit_loop.epoch_loop.batch_progress.current.processed
        if done < trainer.num_training_batches:  # mid-epoch: the next epoch start would not refresh
            checkpoint["mining_refresh"] = {"epoch": self.current_epoch, "n_refresh": self._n_refresh,
                                            "since_refresh": self._since_refresh, "weights": self._refresh_weights}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        self._resume_refresh = checkpoint.get("mining_refresh")
        self._n_refresh = int(checkpoint.get("n_refresh", 0))

    def mine(self, queries: Sequence[int]) -> list[Triplet]:
        if self.miner is None:
            raise ValueError("FinetuneModule(miner=...) is needed for training (the training split's TripletMiner)")
        n_db = len(self.dm.source("train").db_paths)
        db_desc, q_desc = self._cache[:n_db], self._cache[n_db:]
        valid = self._cache_valid
        # unreadable images (skip mode) take no part: a query without a descriptor is not mined (its negative
        # cache row is kept), and no unreadable database image is a positive or negative candidate
        db_valid = None if valid is None or valid[:n_db].all() else valid[:n_db]
        out = []
        for q in queries:
            if valid is not None and not valid[n_db + int(q)]:
                continue
            t = self.miner.mine(int(q), q_desc[int(q)], db_desc, epoch=self.current_epoch, db_valid=db_valid)
            if t is not None:
                out.append(t)
        # DDP: every process mined its own queries; share the updated negative-cache rows so that each
        # holds the whole cache (queries change process between epochs; rank 0 checkpoints it)
        sync_negative_cache(self.miner, [int(q) for q in queries])
        return out

    # ------------------------------------------------------------------ training
    def training_step(self, batch: torch.Tensor, batch_idx: int):
        pending, self._resume_refresh = getattr(self, "_resume_refresh", None), None
        if pending is not None and int(pending["epoch"]) == self.current_epoch:
            # resumed mid-epoch (Lightning does not call on_train_epoch_start then): the cache of the
            # interrupted run, rebuilt from the weights of its last refresh
            self._replay_refresh(pending)
        if self._cache is None or self._since_refresh >= self.refresh_every:
            self.refresh_cache()
        if self._refresh_seconds:
            # one point per refresh, at its step, straight to the loggers: through self.log Lightning would
            # re-emit the last value at every logged step (and keep it in callback_metrics / metrics.json)
            seconds = self._refresh_seconds.pop()
            self._refresh_seconds.clear()
            for lg in self.loggers:
                lg.log_metrics({"train/cache_refresh_s": seconds}, step=self.global_step)
        self._bn_inference_mode()
        queries = batch.tolist()
        # the refresh counts the queries of all processes (DDP: every process has a batch this step)
        self._since_refresh += len(queries) * distributed_world_size()
        triplets = self.mine(queries)
        self.log("train/mined_frac", len(triplets) / max(1, len(queries)), on_step=True, on_epoch=True,
                 batch_size=len(queries))
        if not triplets:
            # no violating negative for any query: a zero loss that still touches every parameter,
            # so that DDP ranks stay in step
            return sum(p.sum() * 0.0 for p in self.model.parameters() if p.requires_grad)
        src = self.dm.source("train")
        flat = []
        for t in triplets:
            flat.append(src.q_paths[t.query])
            flat.append(src.db_paths[t.positive])
            flat.extend(src.db_paths[i] for i in t.negatives)
        loaded = self._image_loader().load(flat)
        images, counts, pos = [], [], 0
        for t in triplets:  # drop unreadable images (skip mode): a triplet needs q, p and >= 1 negative
            q_img, p_img = loaded[pos], loaded[pos + 1]
            negs = [im for im in loaded[pos + 2: pos + 2 + len(t.negatives)] if im is not None]
            pos += 2 + len(t.negatives)
            if q_img is None or p_img is None or not negs:
                continue
            images.extend([q_img, p_img, *negs])
            counts.append(len(negs))
        self._unreadable_train.update(path for path, im in zip(flat, loaded) if im is None)
        if not counts:
            return sum(p.sum() * 0.0 for p in self.model.parameters() if p.requires_grad)
        images = torch.stack(images).to(self.device)
        if self.hparams.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        desc = self.model(images)
        sizes = torch.tensor([2 + c for c in counts])
        starts = torch.cumsum(sizes, 0) - sizes
        q = desc[starts]
        p = desc[starts + 1]
        neg_mask = torch.ones(len(desc), dtype=torch.bool)
        neg_mask[starts] = False
        neg_mask[starts + 1] = False
        n = desc[neg_mask.to(desc.device)]
        loss = self.criterion(q, p, n, counts)
        # TensorBoard tags train/loss_step, train/loss_epoch and train/loss (the epoch mean, as loss_epoch)
        self.log("train/loss_step", loss, on_step=True, on_epoch=False, prog_bar=True, batch_size=len(counts))
        self.log("train/loss_epoch", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=len(counts))
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=len(counts))
        self.log("train/negatives_per_query", float(np.mean(counts)), on_step=False, on_epoch=True,
                 batch_size=len(counts))
        if self.skipped_train_images:
            self.log("train/skipped_images", float(self.skipped_train_images), on_step=False, on_epoch=True,
                     reduce_fx="max", batch_size=len(counts))
        return loss

    # ------------------------------------------------------------------ evaluation
    def _eval_step(self, split: str, batch) -> None:
        if batch is None:
            return
        images, index = batch
        if self.hparams.channels_last:
            images = images.contiguous(memory_format=torch.channels_last)
        d = self.model(images).float()
        buf = self._eval_buffers.get(split)
        if buf is None:
            src = self.dm.source(split)
            n = len(src.db_paths) + len(src.q_paths)
            buf = {"desc": torch.zeros(n, d.shape[1], device=self.device),
                   "count": torch.zeros(n, device=self.device)}
            self._eval_buffers[split] = buf
        buf["desc"].index_add_(0, index.to(self.device), d)
        buf["count"].index_add_(0, index.to(self.device), torch.ones(len(index), device=self.device))

    def validation_step(self, batch, batch_idx: int) -> None:
        self._eval_step("val", batch)

    def test_step(self, batch, batch_idx: int) -> None:
        self._eval_step("test", batch)

    def _gather_descriptors(self, split: str) -> tuple[torch.Tensor, torch.Tensor]:
        """All-gathered descriptors of ``split`` and a mask of the images that were seen.

        Images can be missing when the loop is limited (``fast_dev_run``, ``limit_val_batches``)
        or an unreadable image was skipped; Recall@N is then computed over the images seen, as long
        as they include database images and queries (:meth:`_eval_end`).
        """
        buf = self._eval_buffers.pop(split)
        desc, count = buf["desc"], buf["count"]
        if self.trainer.world_size > 1:
            desc = self.all_gather(desc).sum(0)
            count = self.all_gather(count).sum(0)
        seen = count > 0
        return desc / count.clamp(min=1)[:, None], seen

    def _eval_end(self, split: str) -> dict[str, float]:
        """Recall@N of the split through :func:`evaluate_descriptors` (as ``src.evaluate``): every
        process scores all queries of the all-gathered descriptors, so no further sync is needed.

        A pass that saw no query or no database image has no Recall@N: fine for the sanity check,
        ``fast_dev_run`` and ``overfit_batches`` (smoke tests, nothing monitored); under
        ``trainer.limit_val_batches`` / ``limit_test_batches`` it is an error (the split's loader
        yields its database images first, so a small limit covers no query)."""
        if split not in self._eval_buffers:
            return {}
        src = self.dm.source(split)
        desc, seen = self._gather_descriptors(split)
        desc, seen = desc.cpu().numpy(), seen.cpu().numpy()
        n_db = len(src.db_paths)
        if not seen[:n_db].any() or not seen[n_db:].any():
            tr = self.trainer
            if tr.sanity_checking or tr.fast_dev_run or tr.overfit_batches:
                return {}
            from src.utils.errors import DataError

            what = "query" if seen[:n_db].any() else "database image"
            limit = getattr(tr, f"limit_{split}_batches")
            if limit == 1.0 and not isinstance(limit, int):
                raise DataError(None, f"the {split} pass saw no {what} of the {split} split (all unreadable and "
                                      f"skipped?): no {split}/R@N")
            raise self._limit_error(split, what, limit, n_db, len(src.q_paths))
        res = evaluate_descriptors(desc[n_db:], desc[:n_db], src, ns=self.recall_ns, q_valid=seen[n_db:],
                                   db_valid=seen[:n_db])
        recall = res["recall"]
        for name, v in recall.items():
            self.log(f"{split}/{name}", v, prog_bar=(name in ("R@1", "R@5")), sync_dist=False, rank_zero_only=False)
        for cond, rec in (res["recall_by_condition"] or {}).items():  # e.g. val/night/R@1
            for name, v in rec.items():
                self.log(f"{split}/{cond}/{name}", v, sync_dist=False, rank_zero_only=False)
        if split == "test" and self.hparams.log_images and self.trainer.global_rank == 0:
            qi = np.flatnonzero(seen[n_db:])
            self._log_test_figures(src, res["predictions"][qi], res["correct"][qi], recall, qi)
        return recall

    def _limit_error(self, split: str, what: str, limit, n_db: int, n_q: int) -> Exception:
        from src.utils.errors import DataError

        return DataError(None, f"trainer.limit_{split}_batches={limit} covers no {what} of the {split} split (its "
                               f"loader yields {n_db} database images, then {n_q} queries, in batches of "
                               f"{self.dm.eval_batch_size}): no {split}/R@N; raise it or use 1.0")

    def _check_eval_limit(self, split: str) -> None:
        """Before the first batch: a ``trainer.limit_{split}_batches`` whose batches hold only database
        images (the split's loader yields them first) is refused now, not after an epoch of training
        (:meth:`_eval_end` checks what a pass actually saw). Under DDP every process takes every
        ``world_size``-th image, so the first ``k`` batches of all processes are images ``< k * batch * world_size``."""
        import math

        tr = self.trainer
        if tr.fast_dev_run or tr.overfit_batches:
            return
        try:
            src = self.dm.source(split)
        except KeyError:  # no such split: no pass
            return
        limit = getattr(tr, f"limit_{split}_batches")
        n_db, n_q = len(src.db_paths), len(src.q_paths)
        bs, world = int(self.dm.eval_batch_size), max(int(tr.world_size), 1)
        n_batches = math.ceil(math.ceil((n_db + n_q) / world) / bs)  # per process
        k = min(int(limit), n_batches) if isinstance(limit, int) else int(n_batches * float(limit))
        if k <= 0 or n_db == 0 or n_q == 0:
            return  # no pass (limit 0), or nothing to cover: Lightning / _eval_end say it
        if k * bs * world <= n_db:
            raise self._limit_error(split, "query", limit, n_db, n_q)

    def on_fit_start(self) -> None:
        if self.trainer.enable_validation:
            self._check_eval_limit("val")

    def on_test_start(self) -> None:
        self._check_eval_limit("test")

    def on_validation_epoch_end(self) -> None:
        self._eval_end("val")

    def on_test_epoch_end(self) -> None:
        self._eval_end("test")

    def _log_test_figures(self, src, idx: np.ndarray, correct: np.ndarray, recall: dict, mine: np.ndarray) -> None:
        exp = getattr(self.logger, "experiment", None)
        if exp is None or not hasattr(exp, "add_image"):
            return
        try:
            from src.retrieval.visualize import recall_curve_figure, topk_grid

            n_show = min(8, len(mine))
            grid = topk_grid([src.q_paths[i] for i in mine[:n_show]], src.db_paths, idx[:n_show],
                             correct[:n_show], k=min(5, idx.shape[1]))
            grid = torch.as_tensor(np.asarray(grid))
            if grid.ndim == 3 and grid.shape[-1] == 3:
                grid = grid.permute(2, 0, 1)
            exp.add_image("test/top5", grid, self.global_step)
            exp.add_figure("test/recall_curve", recall_curve_figure(recall), self.global_step)
        except Exception as exc:  # figures are a convenience; never fail a run for them
            self.print(f"[warn] could not log test figures: {exc}")

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self):
        mult = float(self.hparams.get("aggregator_lr_mult", 1.0))
        params = [p for p in self.model.parameters() if p.requires_grad]
        if mult != 1.0:  # two groups: backbone at the base lr, aggregator (+ PCA) at lr * mult
            head_ids = {id(p) for n, p in self.model.named_parameters() if not n.startswith("backbone.")}
            body = [p for p in params if id(p) not in head_ids]
            head = [p for p in params if id(p) in head_ids]
            opt = self.optimizer_factory(params=body or head)
            base_lr = opt.param_groups[0]["lr"]
            if body and head:
                opt.add_param_group({"params": head, "lr": base_lr * mult})
            elif not body:
                opt.param_groups[0]["lr"] = base_lr * mult
        else:
            opt = self.optimizer_factory(params=params)
        if self.scheduler_factory is None:
            return opt
        from src.utils.errors import DataError

        kw = {}
        per_step = "total_steps" in inspect.signature(self.scheduler_factory).parameters  # per-step schedules
        if per_step and math.isfinite(self.trainer.estimated_stepping_batches):
            kw["total_steps"] = max(1, int(self.trainer.estimated_stepping_batches))
        try:
            sched = self.scheduler_factory(optimizer=opt, **kw)
        except (ValueError, TypeError) as exc:
            if per_step and "total_steps" not in kw:  # trainer.max_epochs=-1 without max_steps: no step count
                raise DataError(None, f"the learning-rate schedule needs the run's number of optimiser steps, but "
                                      f"the run has no end (trainer.max_epochs=-1 and no trainer.max_steps): set "
                                      f"one of them ({' '.join(str(exc).split())})") from None
            raise
        asked = self.hparams.get("scheduler_interval")
        # make_scheduler says which; else a schedule over optimiser steps (OneCycleLR) is stepped per step
        interval = getattr(sched, "interval", None) or asked or ("step" if per_step else "epoch")
        if per_step and interval != "step" and getattr(sched, "interval", None) is None:
            raise DataError(None, f"task.module.scheduler_interval={asked}: the learning-rate schedule takes "
                                  "total_steps (the run's optimiser steps) and must be stepped per step "
                                  "(scheduler_interval=step or null)")
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": interval}}
