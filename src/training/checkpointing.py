"""``last.ckpt`` that really is the last state, so that a resumed run continues exactly.

Lightning's ``ModelCheckpoint(save_last=True)`` refreshes ``last.ckpt`` only when it saves a
checkpoint (with a monitored metric: when a new best arrives), so after an epoch that does not
improve, resuming from it silently retrains epochs. :class:`LastCheckpoint` writes it at the end
of every training epoch (after validation) and every ``every_n_train_steps`` optimiser steps (after
the validation Lightning runs at that step, ``val_check_interval``, so that a resumed run does not
skip it; never inside a gradient-accumulation window), always to a temporary name first (a run
killed mid-write keeps the previous ``last.ckpt``). It is a Lightning
:class:`~lightning.pytorch.callbacks.Checkpoint`, so that Lightning runs it after the
``ModelCheckpoint`` (the trainer puts checkpoint callbacks last, in their order, and calls their
``on_train_epoch_end`` after the LightningModule's): the ``ModelCheckpoint`` state in ``last.ckpt``
then holds that epoch's best, not the one before (which ``save_top_k=1`` may have deleted).

Exact continuation also needs (i) the position inside the epoch -- the training loader of
:class:`~src.data.datamodules.VPRDataModule` is resumable (Lightning saves and restores its
``state_dict``), (ii) the mining cache of :class:`~src.training.finetune_module.FinetuneModule`
(rebuilt from the weights of its last refresh, saved in the checkpoint), and (iii) the global
random generators, saved here (Python, NumPy, torch CPU and CUDA).
"""
from __future__ import annotations

import os
import random
import sys
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import Checkpoint, ModelCheckpoint


def rng_state() -> dict[str, Any]:
    """Global generator states as plain data (loadable with ``torch.load(weights_only=True)``)."""
    name, key, pos, has_gauss, gauss = np.random.get_state()
    state = {"python": random.getstate(), "numpy": [name, torch.from_numpy(key.astype(np.int64)), int(pos),
                                                    int(has_gauss), float(gauss)],
             "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    if "python" in state:
        py = state["python"]
        random.setstate((py[0], tuple(py[1]), py[2]) if isinstance(py, (list, tuple)) else py)
    if "numpy" in state:
        name, key, pos, has_gauss, gauss = state["numpy"]
        np.random.set_state((name, np.asarray(key, dtype=np.uint32), pos, has_gauss, gauss))
    if "torch" in state:
        torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def forget_missing_best(trainer: L.Trainer) -> None:
    """After a resume: a ``ModelCheckpoint`` best checkpoint that ``ckpt_path`` names but that is not on
    disk (deleted, or a ``last.ckpt`` written before the ``ModelCheckpoint`` of its epoch had run) is
    forgotten, with one warning, so that the epochs from here on save a new best checkpoint (the test
    at the end would otherwise fail on the missing file, or no later epoch beat its score)."""
    for cb in trainer.checkpoint_callbacks:
        if not isinstance(cb, ModelCheckpoint) or not cb.best_model_path or Path(cb.best_model_path).is_file():
            continue
        if trainer.is_global_zero:
            print(f"[warn] ckpt_path={trainer.ckpt_path}: the best checkpoint it names, {cb.best_model_path}, is "
                  f"missing; the best checkpoint is chosen among the epochs from here on", file=sys.stderr)
        kept = {p: s for p, s in cb.best_k_models.items() if Path(p).is_file()}
        better, worse = (min, max) if cb.mode == "min" else (max, min)
        cb.best_k_models = kept
        cb.best_model_path = better(kept, key=kept.get) if kept else ""
        cb.best_model_score = kept[cb.best_model_path] if kept else None
        cb.kth_best_model_path = worse(kept, key=kept.get) if kept else ""


class LastCheckpoint(Checkpoint):
    """Write ``<dirpath>/<filename>.ckpt`` at each epoch end and every ``every_n_train_steps`` steps.

    ``every_n_train_steps=0`` (or null): epoch ends only. As a ``Checkpoint`` it runs after the
    ``ModelCheckpoint`` callbacks listed before it (:func:`src.training.stages.make_trainer` lists it last).
    """

    def __init__(self, dirpath: str | Path, filename: str = "last", every_n_train_steps: int | None = 0):
        super().__init__()
        self.dirpath = Path(dirpath)
        self.filename = filename
        self.every_n_train_steps = int(every_n_train_steps or 0)
        if self.every_n_train_steps < 0:
            raise ValueError(f"every_n_train_steps must be >= 0, got {every_n_train_steps}")
        self._last_step_saved = -1
        self._step_at_batch_start: int | None = None
        self._save_after_validation = False

    @property
    def path(self) -> Path:
        return self.dirpath / f"{self.filename}.ckpt"

    def save(self, trainer: L.Trainer) -> None:
        if trainer.sanity_checking or trainer.fast_dev_run:
            return
        tmp = self.dirpath / f".{self.filename}.ckpt.tmp"
        if trainer.is_global_zero:
            self.dirpath.mkdir(parents=True, exist_ok=True)
        trainer.save_checkpoint(tmp)  # collective under DDP; rank 0 writes
        if trainer.is_global_zero:
            os.replace(tmp, self.path)
        trainer.strategy.barrier("last_checkpoint")
        self._last_step_saved = trainer.global_step

    def on_train_start(self, trainer, pl_module) -> None:
        if trainer.ckpt_path:
            forget_missing_best(trainer)

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self._step_at_batch_start = trainer.global_step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        n, step = self.every_n_train_steps, trainer.global_step
        if not n or step % n or step == self._last_step_saved or step == self._step_at_batch_start:
            return  # not a save step, or no optimiser step in this batch (inside an accumulation window)
        loop = trainer.fit_loop.epoch_loop
        if loop._num_ready_batches_reached():
            return  # the epoch's last batch: on_train_epoch_end saves, after the epoch-end validation
        if loop._should_check_val_fx(trainer.fit_loop._data_fetcher):
            # Lightning validates after this hook (val_check_interval): a checkpoint written now would
            # make a resumed run skip that validation (and the best checkpoint it chooses)
            self._save_after_validation = True
            return
        self.save(trainer)

    def on_validation_end(self, trainer, pl_module) -> None:
        # after the ModelCheckpoint's / EarlyStopping's on_validation_end: their states include this validation
        if self._save_after_validation and not trainer.sanity_checking:
            self._save_after_validation = False
            self.save(trainer)

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        self.save(trainer)

    def state_dict(self) -> dict[str, Any]:
        return {"rng": rng_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if state_dict.get("rng"):
            set_rng_state(state_dict["rng"])
