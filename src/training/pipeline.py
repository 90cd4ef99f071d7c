"""A training run of ``python -m src.train`` / ``python -m src.demo``: the stages in order.

1. the dataset is prepared and its splits loaded (once for the run);
2. with ``pretrain_stage=<option>`` (fine-tuning only, not when resuming or with
   ``backbone.init_from``): with ``test_before_fit`` the randomly initialised network (k-means
   NetVLAD) is tested first (``untrained_metrics``), then the scene-classification stage runs as a
   run of its own (:func:`~src.training.stages.pretrain_stage_cfg`) and its best checkpoint becomes
   ``backbone.init_from``;
3. the task's data module and module are built (fine-tuning: BatchNorm recalibration and k-means
   NetVLAD init), with ``test_before_fit`` the network is tested before fine-tuning
   (``pretrained_metrics`` when it starts from a pretraining checkpoint, else ``untrained_metrics``);
4. fit, test of the best checkpoint, ``metrics.json`` (final figures, stage timings).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, open_dict

from src.data.images import reset_skipped, skipped_report
from src.training import stages
from src.training.validation import validate_train
from src.utils.io import atomic_write_json
from src.utils.runtime import require_values, stage


def _before_fit(cfg: DictConfig) -> str:
    return "pretrained_metrics" if cfg.backbone.get("init_from") else "untrained_metrics"


def _pretrain_first(cfg: DictConfig, sources: dict, timings: dict, before: dict) -> dict | None:
    """Step 2: the untrained test and the scene-classification stage; returns the stage's result."""
    if not (stages.has_pretrain_stage(cfg) and cfg.task.name == "finetune" and cfg.get("ckpt_path") is None):
        return None
    if cfg.backbone.get("init_from"):
        print(f"[stage] pretraining skipped: backbone.init_from={cfg.backbone.init_from}")
        return None
    if cfg.get("test_before_fit") and "test" in sources:
        L.seed_everything(cfg.seed, workers=True)
        with stage("test untrained network", timings):
            dm, module = stages.build_finetune(cfg, sources)
            stages.init_finetune(cfg, dm, module, {})
            before["untrained_metrics"] = stages.run_test(stages.quiet_trainer(cfg), module, dm)
    with stage("pretrain (scene classification)", timings):
        result = run(stages.pretrain_stage_cfg(cfg))
    if not result.get("best_checkpoint"):
        raise RuntimeError("the pretraining stage wrote no checkpoint")
    with open_dict(cfg):
        cfg.backbone.init_from = result["best_checkpoint"]
    return result


def run(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and test) the configured task; returns the final metrics (also written to metrics.json)."""
    require_values(cfg)
    validate_train(cfg)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    reset_skipped()
    finetune = cfg.task.name == "finetune"
    stages.prepare_dataset(cfg.data, timings)
    sources = stages.place_sources(cfg.data) if finetune else {}
    before: dict[str, dict[str, float]] = {}
    pretrain_result = _pretrain_first(cfg, sources, timings, before)
    L.seed_everything(cfg.seed, workers=True)
    torch.set_float32_matmul_precision("high")
    if finetune:
        dm, module = stages.build_finetune(cfg, sources)
        stages.init_finetune(cfg, dm, module, timings)
    else:
        dm, module = stages.build_pretrain(cfg)
    trainer, loggers = stages.make_trainer(cfg)
    if finetune and cfg.get("test_before_fit") and "test" in dm.sources:
        with stage("test before fine-tuning", timings):
            before[_before_fit(cfg)] = stages.run_test(trainer, module, dm)

    with stage("fit", timings):
        trainer.fit(module, datamodule=dm, ckpt_path=cfg.get("ckpt_path"))
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    best = None
    if trainer.checkpoint_callback is not None and getattr(trainer.checkpoint_callback, "best_model_path", ""):
        best = trainer.checkpoint_callback.best_model_path
    if finetune and cfg.get("test") and "test" in dm.sources:
        with stage("test", timings):
            metrics.update(stages.run_test(trainer, module, dm,
                                               ckpt_path=None if trainer.fast_dev_run else (best or None)))
    timings["total"] = round(time.perf_counter() - t_start, 3)
    result = _result(cfg, trainer, metrics, before, best, timings, pretrain_result)
    if trainer.is_global_zero and cfg.get("metrics_file"):
        atomic_write_json(Path(cfg.paths.output_dir) / cfg.metrics_file, result)
    _log_final_hparams(cfg, loggers, metrics)
    return result


def _result(cfg, trainer, metrics, before, best, timings, pretrain_result) -> dict[str, Any]:
    skipped = skipped_report()
    if skipped["count"]:
        print(f"[warn] {skipped['count']} unreadable image(s) skipped (task.datamodule.on_error_train=skip), "
              f"e.g. {skipped['files'][0]}; listed in {cfg.get('metrics_file') or 'the result'}", file=sys.stderr)
    result = {"task": str(cfg.task.name), "backbone": str(cfg.backbone.name), "data": str(cfg.data.name),
              "metrics": metrics, "untrained_metrics": before.get("untrained_metrics", {}),
              "pretrained_metrics": before.get("pretrained_metrics", {}), "best_checkpoint": best,
              "global_step": int(trainer.global_step), "epoch": int(trainer.current_epoch), "timings_s": timings,
              "output_dir": str(cfg.paths.output_dir), "skipped_images": skipped}
    if cfg.data.get("root"):
        result["data_root"] = str(cfg.data.root)
    if pretrain_result is not None:
        result["pretrain"] = {k: pretrain_result[k] for k in ("metrics", "best_checkpoint", "timings_s")}
    return result


def _log_final_hparams(cfg: DictConfig, loggers: list, metrics: dict[str, float]) -> None:
    """TensorBoard's HPARAMS tab: the config next to the final figures."""
    from lightning.pytorch.loggers import TensorBoardLogger

    from src.utils.runtime import flatten, to_dict

    for lg in loggers:
        if isinstance(lg, TensorBoardLogger):
            lg.log_hyperparams(flatten(to_dict(cfg)), metrics={k: v for k, v in metrics.items()
                                                                if k.startswith(("val/", "test/"))})
