"""A training run of ``python -m src.train`` / ``python -m src.demo``: the stages in order.

1. the dataset is prepared and its splits loaded (once for the run);
2. with ``pretrain_stage=<option>`` (fine-tuning only, not when resuming or with
   ``backbone.init_from``): with ``test_before_fit`` the randomly initialised network (k-means
   NetVLAD) is tested first (``untrained_metrics``), then the scene-classification stage runs as a
   run of its own (:func:`~src.training.stages.pretrain_stage_cfg`) and its best checkpoint becomes
   ``backbone.init_from`` (without one, e.g. ``debug=fast_dev_run``: its final backbone weights,
   ``pretrain/checkpoints/backbone.pt``);
3. the task's data module and module are built (fine-tuning: BatchNorm recalibration and k-means
   NetVLAD init), with ``test_before_fit`` the network is tested before fine-tuning
   (``pretrained_metrics`` when it starts from a pretraining checkpoint, else ``untrained_metrics``).
   Not when resuming (``ckpt_path``): the network is not yet the checkpoint's, so the figures would
   be meaningless; the interrupted run's before-fit figures come back from the checkpoint
   (:class:`BeforeFitMetrics`) or ``before_fit`` in ``metrics.json`` says they are not available;
4. fit, test of the best checkpoint, ``metrics.json`` (final figures, stage timings).
"""
from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from omegaconf import DictConfig, open_dict

from src.data.images import reset_skipped, skipped_report
from src.training import stages
from src.training.validation import backbone_label, check_batch_limits, check_devices_present, validate_train
from src.utils.errors import DataError
from src.utils.io import atomic_write_json
from src.utils.runtime import require_values, stage


BEFORE_FIT_KEYS = ("untrained_metrics", "pretrained_metrics")


def _before_fit(cfg: DictConfig) -> str:
    return "pretrained_metrics" if cfg.backbone.get("init_from") else "untrained_metrics"


class BeforeFitMetrics(Callback):
    """Carries the test-before-fit figures in the run's checkpoints (``last.ckpt``), so that a resumed
    run reports the interrupted run's figures instead of testing a network that is not yet the
    checkpoint's. ``restored`` is True once a checkpoint's figures were loaded."""

    def __init__(self, metrics: dict[str, dict[str, float]] | None = None):
        self.metrics = {k: dict(v) for k, v in (metrics or {}).items()}
        self.restored = False

    def state_dict(self) -> dict[str, Any]:
        # always non-empty, so that the checkpoint says "tested nothing before fit" too
        return {"before_fit": {k: dict(v) for k, v in self.metrics.items()}}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        before = state_dict.get("before_fit")
        if isinstance(before, dict):
            self.metrics = {k: {m: float(x) for m, x in v.items()} for k, v in before.items() if k in BEFORE_FIT_KEYS}
            self.restored = True


@contextmanager
def lightning_errors():
    """A flag Lightning rejects only once ``fit`` / ``test`` has started (``trainer.limit_train_batches``
    below one batch under DDP, ...) is one line, as at the Trainer's construction (:func:`stages.make_trainer`)."""
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    try:
        yield
    except MisconfigurationException as exc:
        raise DataError(None, f"trainer: {' '.join(str(exc).split())}") from None


def _pretrain_weights(result: dict[str, Any]) -> str:
    """What the pretraining stage hands to fine-tuning: its best checkpoint, else its final backbone
    weights (``debug=fast_dev_run`` and ``callbacks=none`` save no best checkpoint)."""
    for key in ("best_checkpoint", "backbone_weights"):
        if result.get(key) and Path(result[key]).is_file():
            return str(result[key])
    raise RuntimeError(f"the pretraining stage in {result.get('output_dir')} wrote no checkpoint or backbone weights")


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
            check_batch_limits(cfg, dm)
            stages.init_finetune(cfg, dm, module, {})
            with lightning_errors():
                before["untrained_metrics"] = stages.run_test(stages.quiet_trainer(cfg), module, dm)
    with stage("pretrain (scene classification)", timings):
        result = run(stages.pretrain_stage_cfg(cfg))
    weights = _pretrain_weights(result)
    if weights != result.get("best_checkpoint"):
        print(f"[stage] the pretraining stage saved no best checkpoint; fine-tuning starts from its final "
              f"backbone weights {weights}")
    with open_dict(cfg):
        cfg.backbone.init_from = weights
    return result


def run(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and test) the configured task; returns the final metrics (also written to metrics.json)."""
    require_values(cfg)
    validate_train(cfg)
    check_devices_present(cfg)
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
        check_batch_limits(cfg, dm)  # before the k-means init
        stages.init_finetune(cfg, dm, module, timings)
    else:
        dm, module = stages.build_pretrain(cfg)
    resuming = cfg.get("ckpt_path") is not None
    carrier = BeforeFitMetrics()
    trainer, loggers = stages.make_trainer(cfg, extra_callbacks=[carrier] if finetune else ())
    if finetune and cfg.get("test_before_fit") and "test" in dm.sources and not resuming:
        with stage("test before fine-tuning", timings), lightning_errors():
            before[_before_fit(cfg)] = stages.run_test(trainer, module, dm)
    elif finetune and cfg.get("test_before_fit") and resuming:
        print("[resume] test_before_fit skipped: the network is not the checkpoint's until fit restores it; "
              "the interrupted run's before-fit figures are carried from the checkpoint")
    carrier.metrics = {k: dict(v) for k, v in before.items()}

    with stage("fit", timings), lightning_errors():
        trainer.fit(module, datamodule=dm, ckpt_path=cfg.get("ckpt_path"))
    before_fit = "tested in this run" if before else "not tested (test_before_fit=false or no test split)"
    if finetune and resuming:
        before.clear()
        before.update(carrier.metrics)
        before_fit = (("carried from the interrupted run (checkpoint ckpt_path)" if before else
                       "not tested in the interrupted run") if carrier.restored else
                      "not available: the checkpoint (ckpt_path) does not hold the interrupted run's before-fit "
                      "figures; see that run's metrics.json")
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}
    best = _best_checkpoint(trainer)
    if finetune and cfg.get("test") and "test" in dm.sources:
        with stage("test", timings), lightning_errors():
            metrics.update(stages.run_test(trainer, module, dm,
                                               ckpt_path=None if trainer.fast_dev_run else (best or None)))
    timings["total"] = round(time.perf_counter() - t_start, 3)
    result = _result(cfg, trainer, metrics, before, best, timings, pretrain_result)
    if finetune:
        result["before_fit"] = before_fit
    else:
        result["backbone_weights"] = _backbone_weights(cfg, trainer, module)
    if trainer.is_global_zero and cfg.get("metrics_file"):
        atomic_write_json(Path(cfg.paths.output_dir) / cfg.metrics_file, result)
    _log_final_hparams(cfg, loggers, result)
    return result


def _model_checkpoint(trainer: L.Trainer) -> ModelCheckpoint | None:
    """The run's best-checkpoint callback (``trainer.checkpoint_callback`` may be ``last.ckpt``'s)."""
    return next((cb for cb in trainer.checkpoint_callbacks if isinstance(cb, ModelCheckpoint)), None)


def _best_checkpoint(trainer: L.Trainer) -> str | None:
    """The best checkpoint to test and report; None without one, or (one warning) when it is not on disk."""
    cb = _model_checkpoint(trainer)
    best = cb.best_model_path if cb is not None and cb.best_model_path else None
    if best and not Path(best).is_file():
        if trainer.is_global_zero:
            print(f"[warn] the best checkpoint {best} is missing (deleted?); the test scores the final weights "
                  f"and best_checkpoint is null", file=sys.stderr)
        return None
    return best


def _result(cfg, trainer, metrics, before, best, timings, pretrain_result) -> dict[str, Any]:
    skipped = skipped_report()
    if skipped["count"]:
        print(f"[warn] {skipped['count']} unreadable image(s) skipped (task.datamodule.on_error_train=skip), "
              f"e.g. {skipped['files'][0]}; listed in {cfg.get('metrics_file') or 'the result'}", file=sys.stderr)
    result = {"task": str(cfg.task.name), "backbone": backbone_label(cfg), "data": str(cfg.data.name),
              "metrics": metrics, "untrained_metrics": before.get("untrained_metrics", {}),
              "pretrained_metrics": before.get("pretrained_metrics", {}), "best_checkpoint": best,
              "global_step": int(trainer.global_step), "epoch": int(trainer.current_epoch), "timings_s": timings,
              "output_dir": str(cfg.paths.output_dir), "skipped_images": skipped}
    if cfg.data.get("root"):
        result["data_root"] = str(cfg.data.root)
    # the best checkpoint's own score (``metrics`` holds the last epoch's figures, not the best's)
    import math

    cb = _model_checkpoint(trainer)
    score = cb.best_model_score if cb is not None and best else None
    score = float(score) if score is not None else None
    result["monitor"] = str(cb.monitor) if cb is not None and cb.monitor else None
    result["best_model_score"] = score if score is not None and math.isfinite(score) else None
    if pretrain_result is not None:
        result["pretrain"] = {k: pretrain_result.get(k) for k in ("metrics", "best_checkpoint", "backbone_weights",
                                                                   "timings_s", "monitor", "best_model_score")}
    return result


def _backbone_weights(cfg: DictConfig, trainer: L.Trainer, module) -> str | None:
    """A pretraining run's plain backbone weights: the ``backbone.pt`` that
    :meth:`~src.training.pretrain_module.PretrainModule.on_fit_end` wrote next to the checkpoints,
    else (no checkpoint callback) the final backbone written to ``<output_dir>/backbone.pt``."""
    cb = trainer.checkpoint_callback
    dirpath = getattr(cb, "dirpath", None) if cb is not None else None
    if dirpath and (Path(dirpath) / "backbone.pt").is_file():
        return str(Path(dirpath) / "backbone.pt")
    if not trainer.is_global_zero or not hasattr(module, "backbone"):
        return None
    from src.utils.io import atomic_path

    path = Path(str(cfg.paths.output_dir)) / "backbone.pt"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        torch.save({"backbone_cfg": dict(module.hparams.backbone_cfg), "state_dict": module.backbone.state_dict()}, tmp)
    return str(path)


def _log_final_hparams(cfg: DictConfig, loggers: list, result: dict[str, Any]) -> None:
    """TensorBoard's HPARAMS tab: the config next to the final figures, under tags of their own
    (``hparams/val/R@1``, ``hparams/test/R@1``, ...) at the run's last step, so that the ``val/*`` /
    ``test/*`` curves get no extra point. The val figure is the best checkpoint's score (the monitor's),
    the checkpoint the test figures are of; without a best checkpoint (the test scored the final weights)
    the last epoch's val figures."""
    from lightning.pytorch.loggers import TensorBoardLogger

    from src.utils.runtime import flatten, to_dict

    metrics = result["metrics"]
    best_score, monitor = result.get("best_model_score"), result.get("monitor")
    if result.get("best_checkpoint") and monitor and best_score is not None:
        val = {str(monitor): float(best_score)}
    else:
        val = {k: v for k, v in metrics.items() if k.startswith("val/")}
    test = {k: v for k, v in metrics.items() if k.startswith("test/")}
    hp = {f"hparams/{k}": v for k, v in {**val, **test}.items()}
    for lg in loggers:
        if isinstance(lg, TensorBoardLogger):
            lg.log_hyperparams(flatten(to_dict(cfg)), metrics=hp, step=int(result["global_step"]))
