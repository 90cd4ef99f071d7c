"""Scene-classification pretraining of a backbone (Places365, or the embedded city's scene set).

The backbone is stored as ``self.backbone`` and the classifier as ``self.head``, so a checkpoint
of this module can be handed to fine-tuning with ``backbone.init_from=<ckpt>`` (the loader takes
the ``backbone.*`` keys and ignores ``head.*``). At the end of fitting a plain backbone state dict
is also written next to the checkpoints as ``backbone.pt``. With ``input_norm`` (the run's
per-image colour normalisation, ``input_norm`` of the config) the images pass through it before the
backbone, as in the fine-tuned :class:`~src.models.place_model.PlaceModel`, so that the backbone sees
in pretraining the inputs it sees later.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

import lightning as L
import torch
from torch import nn
from torchmetrics.classification import MulticlassAccuracy


class PretrainModule(L.LightningModule):
    """Scene classification: ``backbone`` (an object, built from config by :mod:`src.training.stages`)
    + pooling/dropout/linear head. ``backbone_cfg`` (the backbone's config) is saved as a
    hyperparameter so that the checkpoint says which backbone it holds. ``input_norm``: options of
    :class:`~src.data.augment.InstanceColourNorm` (``{}`` = its defaults) applied before the backbone;
    None = none."""

    def __init__(self, backbone: nn.Module, backbone_cfg: Mapping[str, Any], num_classes: int, optimizer: Callable,
                 scheduler: Callable | None = None, label_smoothing: float = 0.0, dropout: float = 0.2,
                 input_norm: Mapping[str, Any] | None = None):
        super().__init__()
        # objects are not saved: checkpoints stay loadable with weights_only=True
        self.save_hyperparameters(logger=False, ignore=["backbone", "optimizer", "scheduler"])
        self.optimizer_factory, self.scheduler_factory = optimizer, scheduler
        self.input_norm = None
        if input_norm is not None:
            from src.data.augment import InstanceColourNorm

            try:
                self.input_norm = InstanceColourNorm(**dict(input_norm))
            except TypeError as exc:  # an unknown key
                raise ValueError(f"input_norm: {exc}") from None
        self.backbone = backbone
        self.head = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Dropout(dropout),
                                  nn.Linear(int(self.backbone.out_channels), int(num_classes)))
        self.criterion = nn.CrossEntropyLoss(label_smoothing=label_smoothing)
        top5 = min(5, int(num_classes))
        self.train_top1 = MulticlassAccuracy(num_classes, top_k=1, average="micro")
        self.val_top1 = MulticlassAccuracy(num_classes, top_k=1, average="micro")
        self.val_top5 = MulticlassAccuracy(num_classes, top_k=top5, average="micro")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.backbone(self.input_norm(x) if self.input_norm is not None else x))

    def training_step(self, batch, batch_idx: int):
        x, y = batch
        logits = self(x)
        loss = self.criterion(logits, y)
        self.train_top1(logits, y)
        # TensorBoard tags train/loss_step, train/loss_epoch and train/loss (the epoch mean, as loss_epoch)
        self.log("train/loss_step", loss, on_step=True, on_epoch=False, prog_bar=True, batch_size=len(y))
        self.log("train/loss_epoch", loss, on_step=False, on_epoch=True, prog_bar=True, batch_size=len(y))
        self.log("train/loss", loss, on_step=False, on_epoch=True, batch_size=len(y))
        self.log("train/top1", self.train_top1, on_step=False, on_epoch=True, batch_size=len(y))
        return loss

    def validation_step(self, batch, batch_idx: int) -> None:
        x, y = batch
        logits = self(x)
        self.val_top1(logits, y)
        self.val_top5(logits, y)
        self.log("val/loss", self.criterion(logits, y), on_epoch=True, sync_dist=True, batch_size=len(y))
        self.log("val/top1", self.val_top1, on_epoch=True, prog_bar=True, batch_size=len(y))
        self.log("val/top5", self.val_top5, on_epoch=True, batch_size=len(y))

    def on_fit_end(self) -> None:
        if self.trainer.is_global_zero and self.trainer.checkpoint_callback is not None:
            dirpath = getattr(self.trainer.checkpoint_callback, "dirpath", None)
            if dirpath:
                from src.utils.io import atomic_path

                path = Path(dirpath) / "backbone.pt"
                with atomic_path(path) as tmp:
                    torch.save({"backbone_cfg": dict(self.hparams.backbone_cfg),
                                "state_dict": self.backbone.state_dict()}, tmp)

    def configure_optimizers(self):
        opt = self.optimizer_factory(params=[p for p in self.parameters() if p.requires_grad])
        if self.scheduler_factory is None:
            return opt
        return {"optimizer": opt, "lr_scheduler": {"scheduler": self.scheduler_factory(optimizer=opt),
                                                   "interval": "epoch"}}
