"""Training entry point: ``python -m src.train [overrides]``.

Examples
--------
python -m src.train backbone=msgc                                  # triplet fine-tuning on the embedded city
python -m src.train task=pretrain backbone=msgc                    # scene-classification pretraining
python -m src.train -m backbone=vgg16,alexnet,mobilenetv3,ghostnet,msgc   # Hydra multirun
python -m src.train ckpt_path=logs/train/runs/<run>/checkpoints/last.ckpt  # resume
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from src.data.images import reset_skipped, skipped_report
from src.training.validation import validate_train
from src.utils.errors import DataError
from src.utils.io import atomic_write_json
from src.utils.runtime import cli_errors, flatten, require_values, stage, to_dict


def _build_model(cfg: DictConfig, build):
    """The network of the task; a bad architecture option (``backbone.trainable_from=conv9``) is one line."""
    try:
        return build()
    except (ValueError, KeyError) as exc:
        if isinstance(exc, DataError):
            raise
        raise DataError(None, f"backbone={cfg.backbone.name}: {str(exc).strip(chr(39))}") from None


def build_sources(cfg: DictConfig, timings: dict[str, float] | None = None) -> dict[str, Any]:
    """Prepare the dataset if it has a preparation step (the synthetic city) and load its splits."""
    if cfg.data.get("prepare") is not None:
        with stage(f"prepare dataset ({cfg.data.name})", timings):
            instantiate(cfg.data.prepare)
    splits = cfg.data.get("splits") or {}
    return {name: instantiate(split_cfg) for name, split_cfg in splits.items() if split_cfg is not None}


def build_finetune(cfg: DictConfig, timings: dict[str, float]):
    sources = build_sources(cfg, timings)
    dm = instantiate(cfg.task.datamodule)(sources=sources)
    if "train" in sources and len(dm.train_queries()) == 0:
        where = OmegaConf.select(cfg, "data.splits.train.mat_path") or cfg.data.name
        raise DataError(where, f"no training query has a database image within mining.pos_thr="
                               f"{cfg.task.datamodule.mining.pos_thr} m: nothing to train on (wrong coordinates or threshold?)")
    model_cfg = {"backbone": to_dict(cfg.backbone), "aggregator": to_dict(cfg.aggregator)}
    module = _build_model(cfg, lambda: instantiate(cfg.task.module)(model_cfg=model_cfg))
    init_cfg = cfg.task.get("netvlad_init")
    if cfg.get("ckpt_path") is None and init_cfg is not None and init_cfg.enabled and "train" in sources:
        from src.training.descriptors import recalibrate_batchnorm
        from src.training.netvlad_setup import init_netvlad

        if cfg.task.module.get("bn_mode", "train") == "recalibrate":
            # BatchNorm statistics of the (untrained or pretrained) backbone on this data first:
            # the k-means init and the untrained baseline then see well-scaled features
            recalibrate_batchnorm(module.model, dm, int(cfg.task.module.get("bn_images", 256)), seed=cfg.seed,
                                  query_frac=float(cfg.task.module.get("bn_query_frac", 0.5)))
        with stage("netvlad k-means init", timings):
            init_netvlad(module.model, dm, num_descriptors=init_cfg.num_descriptors, num_images=init_cfg.num_images,
                         cache_dir=cfg.paths.cache_dir if init_cfg.cache else None, seed=cfg.seed,
                         dataset_name=f"{cfg.data.name}", backbone_name=str(cfg.backbone.name))
    return dm, module


def build_pretrain(cfg: DictConfig, timings: dict[str, float]):
    if cfg.data.get("scenes") is None:
        raise DataError(None, f"task=pretrain: data={cfg.data.name} has no scene-classification set; use "
                              "data=places365 or data=synthetic")
    if cfg.data.get("prepare") is not None:
        with stage("prepare dataset", timings):
            instantiate(cfg.data.prepare)
    dm = instantiate(cfg.task.datamodule)(dataset_factory=instantiate(cfg.data.scenes))
    module = _build_model(cfg, lambda: instantiate(cfg.task.module)(backbone_cfg=to_dict(cfg.backbone),
                                                                    num_classes=dm.num_classes))
    return dm, module


CONF_DIR = Path(__file__).resolve().parents[1] / "conf"


def pretrain_stage_cfg(cfg: DictConfig) -> DictConfig:
    """The config of the pretraining stage that runs before fine-tuning (``pretrain_stage``).

    It is the run's own config with ``task`` replaced by ``conf/task/pretrain.yaml`` (merged with
    ``pretrain_stage.task``), ``trainer`` merged with ``pretrain_stage.trainer``, ``data`` replaced
    by ``conf/data/<pretrain_stage.data_config>.yaml`` merged with ``pretrain_stage.data`` (or kept:
    the synthetic city carries its own scene set), and outputs in ``<output_dir>/pretrain``.
    """
    st = cfg.pretrain_stage
    out = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    with open_dict(out):
        out.task = OmegaConf.merge(OmegaConf.load(CONF_DIR / "task" / "pretrain.yaml"), st.get("task") or {})
        out.trainer = OmegaConf.merge(cfg.trainer, st.get("trainer") or {})
        if st.get("data_config"):
            out.data = OmegaConf.merge(OmegaConf.load(CONF_DIR / "data" / f"{st.data_config}.yaml"),
                                       st.get("data") or {})
        elif st.get("data"):
            out.data = OmegaConf.merge(cfg.data, st.data)
        out.paths.output_dir = str(Path(str(cfg.paths.output_dir)) / "pretrain")
        out.pretrain_stage = None
        out.test_before_fit = False
        out.test = False
        out.ckpt_path = None
        out.metrics_file = "metrics.json"
    return out


def test_untrained(cfg: DictConfig) -> dict[str, float]:
    """Recall@N on the test split of the randomly initialised network (after its k-means init)."""
    timings: dict[str, float] = {}
    dm, module = build_finetune(cfg, timings)
    if "test" not in dm.sources:
        return {}
    trainer = L.Trainer(accelerator=cfg.trainer.get("accelerator", "cpu"), devices=1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)
    trainer.test(module, datamodule=dm, verbose=False)
    return {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/") and v.numel() == 1}


def _resume_into_checkpoint_folder(cfg: DictConfig) -> None:
    """Resuming from ``<run>/checkpoints/last.ckpt`` keeps writing checkpoints there.

    Lightning's ModelCheckpoint restores its best-so-far only when its folder is unchanged; in a
    new folder the resumed run would forget the best epoch of the interrupted one (and test
    another checkpoint than an uninterrupted run would).
    """
    ckpt = cfg.get("ckpt_path")
    cbs = cfg.get("callbacks") or {}
    if not ckpt or Path(str(ckpt)).parent.name != "checkpoints":
        return
    folder = str(Path(str(ckpt)).resolve().parent)
    with open_dict(cfg):
        for name in ("model_checkpoint", "last_checkpoint"):
            if cbs.get(name) is not None and "dirpath" in cbs[name]:
                cfg.callbacks[name].dirpath = folder
    print(f"[resume] from {ckpt}; checkpoints continue in {folder}")


def _cpu_sync_batchnorm_off(cfg: DictConfig) -> None:
    """SyncBatchNorm needs CUDA modules: on CPU (``trainer=ddp`` without GPUs) use plain BatchNorm."""
    tr = cfg.trainer
    accel = str(tr.get("accelerator", "auto"))
    on_gpu = accel in ("gpu", "cuda") or (accel == "auto" and torch.cuda.is_available())
    if tr.get("sync_batchnorm") and not on_gpu:
        print("[note] trainer.sync_batchnorm=false: SyncBatchNorm works on GPUs only (running on the CPU)")
        with open_dict(cfg):
            cfg.trainer.sync_batchnorm = False


def train(cfg: DictConfig) -> dict[str, Any]:
    """Fit (and test) the configured task; returns the final metrics."""
    require_values(cfg)
    validate_train(cfg)
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    reset_skipped()
    pretrain_result = None
    untrained_first: dict[str, float] = {}
    wants_pretrain = cfg.get("pretrain_stage") and cfg.task.name == "finetune" and cfg.get("ckpt_path") is None
    if wants_pretrain and cfg.backbone.get("init_from"):
        print(f"[stage] pretraining skipped: backbone.init_from={cfg.backbone.init_from}")
    elif wants_pretrain:
        if cfg.get("test_before_fit"):
            # the randomly initialised network (k-means NetVLAD), before any training stage
            L.seed_everything(cfg.seed, workers=True)
            with stage("test untrained network", timings):
                untrained_first = test_untrained(cfg)
        with stage("pretrain (scene classification)", timings):
            pretrain_result = train(pretrain_stage_cfg(cfg))
        if not pretrain_result.get("best_checkpoint"):
            raise RuntimeError("the pretraining stage wrote no checkpoint")
        with open_dict(cfg):
            cfg.backbone.init_from = pretrain_result["best_checkpoint"]
    L.seed_everything(cfg.seed, workers=True)
    torch.set_float32_matmul_precision("high")
    task = cfg.task.name
    if task == "finetune":
        dm, module = build_finetune(cfg, timings)
    elif task == "pretrain":
        dm, module = build_pretrain(cfg, timings)
    else:
        raise ValueError(f"unknown task.name '{task}' (finetune | pretrain)")

    _cpu_sync_batchnorm_off(cfg)
    _resume_into_checkpoint_folder(cfg)
    loggers = [instantiate(lg) for lg in (cfg.get("logger") or {}).values() if lg is not None]
    callbacks = [instantiate(cb) for cb in (cfg.get("callbacks") or {}).values() if cb is not None]
    trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
    for lg in loggers:
        lg.log_hyperparams(flatten(to_dict(cfg)))

    untrained: dict[str, float] = {}
    if task == "finetune" and cfg.get("test_before_fit") and "test" in dm.sources:
        with stage("test before fine-tuning", timings):
            trainer.test(module, datamodule=dm, verbose=False)
        untrained = {k: float(v) for k, v in trainer.callback_metrics.items()
                     if k.startswith("test/") and v.numel() == 1}

    with stage("fit", timings):
        trainer.fit(module, datamodule=dm, ckpt_path=cfg.get("ckpt_path"))
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if v.numel() == 1}

    best = None
    if trainer.checkpoint_callback is not None and getattr(trainer.checkpoint_callback, "best_model_path", ""):
        best = trainer.checkpoint_callback.best_model_path
    if task == "finetune" and cfg.get("test") and "test" in dm.sources:
        with stage("test", timings):
            trainer.test(module, datamodule=dm, ckpt_path=None if trainer.fast_dev_run else (best or None),
                         verbose=False)
        metrics.update({k: float(v) for k, v in trainer.callback_metrics.items()
                        if k.startswith("test/") and v.numel() == 1})
    timings["total"] = round(time.perf_counter() - t_start, 3)
    skipped = skipped_report()
    if skipped["count"]:
        print(f"[warn] {skipped['count']} unreadable image(s) skipped (task.datamodule.on_error_train=skip), "
              f"e.g. {skipped['files'][0]}; listed in {cfg.get('metrics_file') or 'the result'}", file=sys.stderr)
    result = {"task": task, "backbone": str(cfg.backbone.name), "data": str(cfg.data.name),
              "metrics": metrics, "untrained_metrics": untrained_first or untrained,
              "before_finetune_metrics": untrained if untrained_first else {}, "best_checkpoint": best, "global_step": int(trainer.global_step),
              "epoch": int(trainer.current_epoch), "timings_s": timings,
              "output_dir": str(cfg.paths.output_dir), "skipped_images": skipped}
    if pretrain_result is not None:
        result["pretrain"] = {"metrics": pretrain_result["metrics"], "best_checkpoint": pretrain_result["best_checkpoint"],
                              "timings_s": pretrain_result["timings_s"]}
    if trainer.is_global_zero and cfg.get("metrics_file"):
        atomic_write_json(Path(cfg.paths.output_dir) / cfg.metrics_file, result)
    from lightning.pytorch.loggers import TensorBoardLogger

    for lg in loggers:  # TensorBoard's HPARAMS tab: the config next to the final figures
        if isinstance(lg, TensorBoardLogger):
            lg.log_hyperparams(flatten(to_dict(cfg)), metrics={k: v for k, v in metrics.items()
                                                                if k.startswith(("val/", "test/"))})
    return result


@hydra.main(version_base="1.3", config_path="../conf", config_name="train")
@cli_errors
def main(cfg: DictConfig) -> float | None:
    result = train(cfg)
    print(json.dumps({"metrics": result["metrics"], "output_dir": result["output_dir"]}, indent=2))
    return result["metrics"].get(str(cfg.task.monitor))


if __name__ == "__main__":
    main()
