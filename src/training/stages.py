"""The stages of a training run, one function each (:mod:`src.training.pipeline` runs them in order).

* :func:`prepare_dataset`, :func:`place_sources` -- the dataset's preparation step (the synthetic
  city is generated or found in its cache) and its splits; also used by :mod:`src.training.eval_job`.
* :func:`build_finetune` / :func:`build_pretrain` -- data module and LightningModule of the task,
  the network (:func:`~src.models.place_model.build_place_model` / the backbone), the loss and the
  miner instantiated from config and handed in as objects.
* :func:`init_finetune` -- BatchNorm recalibration and the k-means NetVLAD initialisation.
* :func:`make_trainer`, :func:`run_test` -- the Lightning trainer of the run and a test pass.
* :func:`pretrain_stage_cfg` -- the config of the optional scene-classification stage, from the
  composed ``pretrain_stage`` node (``conf/pretrain_stage/``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Iterable

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf, open_dict

from src.utils.errors import DataError
from src.training.validation import backbone_label
from src.utils.runtime import stage, to_dict


def prepare_dataset(data_cfg: DictConfig, timings: dict[str, float] | None = None) -> None:
    """Run the dataset's preparation step, if it has one (the synthetic city: generate or reuse).

    First a leading ``~`` of ``data.root`` is expanded in ``data_cfg`` itself
    (:func:`src.data.synthetic.naming.expand_data_root`): the preparation, the split loaders and the run's
    record then all read the same folder."""
    from src.data.synthetic.naming import expand_data_root

    expand_data_root(data_cfg)
    if data_cfg.get("prepare") is not None:
        with stage(f"prepare dataset ({data_cfg.name})", timings):
            instantiate(data_cfg.prepare)


def place_sources(data_cfg: DictConfig, names: Iterable[str] | None = None) -> dict[str, Any]:
    """The :class:`~src.data.sources.PlaceSource` of each split (or of the splits ``names``)."""
    splits = data_cfg.get("splits") or {}
    wanted = None if names is None else set(names)
    return {name: instantiate(c) for name, c in splits.items() if c is not None and (wanted is None or name in wanted)}


def _network(cfg: DictConfig, build: Callable):
    """The network of the task; a bad architecture option (``backbone.trainable_from=conv9``) is one line."""
    try:
        return build()
    except (ValueError, KeyError) as exc:
        if isinstance(exc, DataError):
            raise
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)  # no KeyError quotes
        raise DataError(None, f"backbone={backbone_label(cfg)}: {msg}") from None


def build_finetune(cfg: DictConfig, sources: dict[str, Any]):
    """The VPR data module and the :class:`~src.training.finetune_module.FinetuneModule` of ``cfg``."""
    from src.models.place_model import build_place_model

    dm = instantiate(cfg.task.datamodule)(sources=sources)
    if "train" in sources and len(dm.train_queries()) == 0:
        where = OmegaConf.select(cfg, "data.splits.train.mat_path") or cfg.data.name
        raise DataError(where, f"no training query has a database image within mining.pos_thr="
                               f"{dm.miner.pos_thr:g} m: nothing to train on (wrong coordinates or threshold?)")
    model_cfg = {"backbone": to_dict(cfg.backbone), "aggregator": to_dict(cfg.aggregator)}
    if cfg.get("input_norm") is not None:  # per-image colour normalisation carried by the model (and checkpoint)
        model_cfg["input_norm"] = to_dict(cfg.input_norm)
    model = _network(cfg, lambda: build_place_model(model_cfg["backbone"], model_cfg["aggregator"],
                                                    input_norm=model_cfg.get("input_norm")))
    module = instantiate(cfg.task.module)(model=model, model_cfg=model_cfg, data=dm,
                                          miner=dm.miner if "train" in sources else None)
    return dm, module


def init_finetune(cfg: DictConfig, dm, module, timings: dict[str, float]) -> None:
    """BatchNorm statistics on this data (``bn_mode=recalibrate``), then the k-means NetVLAD init
    (``task.netvlad_init.enabled``, an aggregator with clusters); neither when resuming.

    The recalibration depends on ``bn_mode`` only: with the k-means init off (or skipped for an aggregator
    without clusters, e.g. GeM) the test before fine-tuning still sees this data's BatchNorm statistics."""
    if cfg.get("ckpt_path") is not None or "train" not in dm.sources:
        return
    from src.training.batchnorm import recalibrate_batchnorm
    from src.training.netvlad_setup import has_kmeans_init, init_netvlad, skip_note

    init_cfg = cfg.task.get("netvlad_init")
    if cfg.task.module.get("bn_mode", "train") == "recalibrate":
        # BatchNorm statistics of the (untrained or pretrained) backbone on this data first:
        # the k-means init and the test before fine-tuning then see well-scaled features
        recalibrate_batchnorm(module.model, dm, int(cfg.task.module.get("bn_images", 256)), seed=cfg.seed,
                              query_frac=float(cfg.task.module.get("bn_query_frac", 0.5)))
    if init_cfg is None or not init_cfg.enabled:
        return
    if not has_kmeans_init(module.model.aggregator):  # e.g. GeM: nothing to initialise, one note
        print(skip_note(module.model.aggregator), flush=True)
        return
    with stage("netvlad k-means init", timings):
        init_netvlad(module.model, dm, num_descriptors=init_cfg.num_descriptors, num_images=init_cfg.num_images,
                     cache_dir=cfg.paths.cache_dir if init_cfg.cache else None, seed=cfg.seed,
                     dataset_name=f"{cfg.data.name}", backbone_name=backbone_label(cfg))


def build_pretrain(cfg: DictConfig):
    """The scene-classification data module and :class:`~src.training.pretrain_module.PretrainModule`
    (with the run's ``input_norm`` before the backbone, as the fine-tuned model applies it)."""
    if cfg.data.get("scenes") is None:
        raise DataError(None, f"task=pretrain: data={cfg.data.name} has no scene-classification set; use "
                              "data=places365 or data=synthetic")
    dm = instantiate(cfg.task.datamodule)(dataset_factory=instantiate(cfg.data.scenes))
    backbone_cfg = to_dict(cfg.backbone)
    backbone = _network(cfg, lambda: instantiate(backbone_cfg))
    # the run's per-image colour normalisation before the backbone, as the fine-tuned model applies it
    input_norm = to_dict(cfg.input_norm) if cfg.get("input_norm") is not None else None
    module = _network(cfg, lambda: instantiate(cfg.task.module)(backbone=backbone, backbone_cfg=backbone_cfg,
                                                                num_classes=dm.num_classes, input_norm=input_norm))
    return dm, module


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


def make_trainer(cfg: DictConfig, extra_callbacks: Iterable[L.Callback] = ()) -> tuple[L.Trainer, list]:
    """The run's trainer with its callbacks (the config's, then ``extra_callbacks``; ``last.ckpt``'s
    :class:`~src.training.checkpointing.LastCheckpoint` last, so that it saves the state after the
    epoch's ``ModelCheckpoint``) and loggers (the config logged as hyperparameters). Without a
    checkpoint callback (``callbacks=none``) no checkpoint is written: not Lightning's default one."""
    from hydra.errors import InstantiationException
    from lightning.fabric.utilities.exceptions import MisconfigurationException
    from lightning.pytorch.callbacks import Checkpoint

    from src.training.checkpointing import LastCheckpoint
    from src.utils.runtime import flatten

    _cpu_sync_batchnorm_off(cfg)
    _resume_into_checkpoint_folder(cfg)
    loggers = [instantiate(lg) for lg in (cfg.get("logger") or {}).values() if lg is not None]
    callbacks = [instantiate(cb) for cb in (cfg.get("callbacks") or {}).values() if cb is not None]
    callbacks += list(extra_callbacks)
    callbacks.sort(key=lambda cb: isinstance(cb, LastCheckpoint))  # stable: the others keep their order
    kwargs = {}
    if "enable_checkpointing" not in cfg.trainer and not any(isinstance(cb, Checkpoint) for cb in callbacks):
        kwargs["enable_checkpointing"] = False
    try:
        trainer: L.Trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, **kwargs)
    except InstantiationException as exc:
        # a flag Lightning rejects (trainer.gradient_clip_algorithm=foo) is one line; precision,
        # accelerator and strategy are checked before any work (validation.validate_train)
        cause = exc.__cause__
        if isinstance(cause, (ValueError, MisconfigurationException)) and not isinstance(cause, DataError):
            raise DataError(None, f"trainer: {' '.join(str(cause).split())}") from None
        raise
    for lg in loggers:
        lg.log_hyperparams(flatten(to_dict(cfg)))
    return trainer, loggers


def quiet_trainer(cfg: DictConfig) -> L.Trainer:
    """A one-device trainer without loggers, checkpoints or progress bar (a test pass outside the run),
    in the run's ``trainer.precision`` and ``trainer.deterministic``, as its other test passes."""
    tr = cfg.trainer
    return L.Trainer(accelerator=tr.get("accelerator", "cpu"), devices=1, precision=tr.get("precision", "32-true"),
                     deterministic=tr.get("deterministic", False), logger=False,
                     enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False)


def run_test(trainer: L.Trainer, module, dm, ckpt_path: str | None = None) -> dict[str, float]:
    """Run the test split; its scalar ``test/...`` metrics."""
    trainer.test(module, datamodule=dm, ckpt_path=ckpt_path, verbose=False)
    return {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("test/") and v.numel() == 1}


def has_pretrain_stage(cfg: DictConfig) -> bool:
    """An option of ``conf/pretrain_stage/`` is selected (it composes the stage's task)."""
    return OmegaConf.select(cfg, "pretrain_stage.task.module") is not None


def pretrain_stage_cfg(cfg: DictConfig) -> DictConfig:
    """The config of the pretraining stage that runs before fine-tuning (``pretrain_stage=...``).

    It is the run's own config with ``task`` = ``pretrain_stage.task`` (conf/task/pretrain.yaml as
    composed by the stage option), ``trainer`` merged with ``pretrain_stage.trainer``, ``backbone``
    merged with ``pretrain_stage.backbone`` (the options set ``trainable_from: null``: the stage trains
    every layer, whatever the fine-tuning freezes), ``data`` = ``pretrain_stage.data`` (null: the run's
    own data, e.g. the city's scene set), and outputs in ``<output_dir>/pretrain``. Interpolations
    resolve in the stage's config (``${trainer.max_epochs}`` is the stage's).
    """
    st = cfg.pretrain_stage
    out = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))
    with open_dict(out):
        out.task = OmegaConf.create(OmegaConf.to_container(st.task, resolve=False))
        out.trainer = OmegaConf.merge(cfg.trainer, st.get("trainer") or {})
        out.backbone = OmegaConf.merge(out.backbone, st.get("backbone") or {})
        if st.get("data") is not None:
            out.data = OmegaConf.create(OmegaConf.to_container(st.data, resolve=False))
        out.paths.output_dir = str(Path(str(cfg.paths.output_dir)) / "pretrain")
        out.pretrain_stage = None
        out.test_before_fit = False
        out.test = False
        out.ckpt_path = None
        out.metrics_file = "metrics.json"
    return out
