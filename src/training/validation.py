"""Checks of a ``src.train`` / ``src.evaluate`` config before any work (see :mod:`src.utils.validate`)."""
from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from src.utils.errors import DataError
from src.utils.validate import (check_bool, check_checkpoint, check_choice, check_device, check_float, check_int,
                                check_int_list, check_limit, check_size, check_writable)


def validate_train(cfg: DictConfig) -> None:
    check_int(cfg, "seed", lo=0, hi=2**32 - 1)  # numpy's / Lightning's seed range (seed_everything)
    t = "trainer"
    check_int(cfg, f"{t}.max_epochs", lo=-1)
    check_int(cfg, f"{t}.min_epochs", lo=0, allow_none=True)
    if OmegaConf.select(cfg, f"{t}.max_steps") is not None:
        check_int(cfg, f"{t}.max_steps", lo=-1)
    check_int(cfg, f"{t}.log_every_n_steps", lo=1, allow_none=True)
    check_int(cfg, f"{t}.check_val_every_n_epoch", lo=1, allow_none=True)
    check_int(cfg, f"{t}.num_sanity_val_steps", lo=-1, allow_none=True)
    devices = OmegaConf.select(cfg, f"{t}.devices")
    if not (devices == "auto" or (isinstance(devices, int) and not isinstance(devices, bool) and devices >= 1)
            or OmegaConf.is_list(devices)):
        raise DataError(None, f"trainer.devices={devices!r}: expected an integer >= 1, a list of ids or auto")
    for name in ("limit_train_batches", "limit_val_batches", "limit_test_batches", "overfit_batches"):
        check_limit(cfg, f"{t}.{name}")
    fdr = OmegaConf.select(cfg, f"{t}.fast_dev_run")
    if not (isinstance(fdr, bool) or (isinstance(fdr, int) and fdr >= 0)):
        raise DataError(None, f"trainer.fast_dev_run={fdr!r}: expected true, false or a number of batches")
    _check_lightning_flags(cfg, t)
    for key in ("test", "test_before_fit"):  # the string "no" would count as true
        if key in cfg:
            check_bool(cfg, key)
    _check_input_norm(cfg)

    task = cfg.task.name
    if task == "finetune":
        _check_finetune_splits(cfg)
    _check_task_options(cfg, "task")
    _check_schedule_length(cfg, "task", "trainer")
    dm, mod = "task.datamodule", "task.module"
    if task == "finetune":
        if OmegaConf.select(cfg, f"{dm}.colour_norm") is not None:
            from src.data.datamodules import COLOUR_NORM_REMOVED

            raise DataError(None, COLOUR_NORM_REMOVED)
        check_int(cfg, f"{dm}.eval_batch_size", lo=1)
        check_int(cfg, f"{dm}.max_train_queries", lo=1, allow_none=True)
        check_choice(cfg, f"{dm}.on_error_train", ("raise", "skip"))
        check_choice(cfg, f"{dm}.on_error_eval", ("raise", "skip"))
        # null: the training split's own radius (the data module checks the pair then)
        pos = check_float(cfg, f"{dm}.mining.pos_thr", lo=0.0, lo_open=True, allow_none=True)
        neg = check_float(cfg, f"{dm}.mining.neg_thr", lo=0.0, lo_open=True, allow_none=True)
        if pos is not None and neg is not None and neg < pos:
            raise DataError(None, f"task.datamodule.mining.neg_thr={neg} is below mining.pos_thr={pos}: a place "
                                  "cannot be both a positive and a negative")
        check_int(cfg, f"{dm}.mining.num_neg_samples", lo=1)
        check_int(cfg, f"{dm}.mining.num_negs", lo=1)
        check_int(cfg, f"{dm}.mining.neg_cache_size", lo=0)
        check_float(cfg, f"{mod}.loss.margin", lo=0.0, lo_open=True)
        check_int(cfg, f"{mod}.refresh_every", lo=1)
        check_int(cfg, f"{mod}.loader_threads", lo=1)
        check_int(cfg, f"{mod}.bn_images", lo=1)
        check_float(cfg, f"{mod}.bn_query_frac", lo=0.0, hi=1.0)
        check_choice(cfg, f"{mod}.bn_mode", ("recalibrate", "train"))
        check_int_list(cfg, f"{mod}.recall_ns", lo=1)
        _check_monitored_recall(cfg)
        if cfg.task.get("netvlad_init") is not None:
            nd = check_int(cfg, "task.netvlad_init.num_descriptors", lo=1)
            check_int(cfg, "task.netvlad_init.num_images", lo=1)
            k = OmegaConf.select(cfg, "aggregator.num_clusters")
            if (cfg.task.netvlad_init.get("enabled", True) and isinstance(k, int) and not isinstance(k, bool)
                    and nd < k):
                raise DataError(None, f"task.netvlad_init.num_descriptors={nd} is below aggregator.num_clusters={k}:"
                                      f" the k-means init needs at least one local descriptor per cluster (raise "
                                      f"it to >= {k})")
        from src.data.augment import AUGMENT_TARGETS

        check_choice(cfg, f"{dm}.augment_target", AUGMENT_TARGETS)
        if (OmegaConf.select(cfg, "pretrain_stage.task.module") is not None and not cfg.get("ckpt_path")
                and not cfg.backbone.get("init_from")):  # the stage runs (pipeline._pretrain_first): check it now
            _check_task_options(cfg, "pretrain_stage.task")
            if OmegaConf.select(cfg, "pretrain_stage.trainer") is not None:
                _check_lightning_flags(cfg, "pretrain_stage.trainer")
            # the stage's task and trainer as stages.pretrain_stage_cfg composes them: its interpolations
            # (T_max: ${trainer.max_epochs}) resolve in the stage's own trainer
            st = cfg.pretrain_stage
            stage_cfg = OmegaConf.create({"task": OmegaConf.to_container(st.task, resolve=False),
                                          "trainer": OmegaConf.merge(cfg.trainer, st.get("trainer") or {})})
            _check_schedule_length(stage_cfg, "task", "trainer", shown="pretrain_stage.")
    if OmegaConf.select(cfg, "callbacks.last_checkpoint") is not None:
        check_int(cfg, "callbacks.last_checkpoint.every_n_train_steps", lo=0, allow_none=True)

    _check_model_targets(cfg)
    # ``name`` is an optional label (base.py): without it the checkpoints' labels are not compared
    label = cfg.backbone.get("name")
    backbone = None if label is None else str(label)
    if cfg.get("ckpt_path"):
        info = check_checkpoint(cfg.ckpt_path, "ckpt_path", kinds=(task,), backbone=backbone,
                                hint=f" to resume task={task}")
        if "optimizer_states" not in info["ckpt"]:
            raise DataError(cfg.ckpt_path, "ckpt_path: a weights-only checkpoint (the best one of a run, for "
                                           "evaluation and deployment); resume from that run's last.ckpt, or start "
                                           "a new run from these weights with backbone.init_from=")
        _check_resumed_model(cfg, info)
    init_from = cfg.backbone.get("init_from")
    if init_from:
        check_checkpoint(init_from, "backbone.init_from", kinds=("pretrain", "finetune", "plain"), backbone=backbone)
    _check_frozen_layers_are_loaded(cfg)
    _check_metrics_file(cfg)


def backbone_label(cfg: DictConfig) -> str:
    """The backbone's label for messages: its ``name`` (optional, :mod:`src.models.backbones.base`), else the
    class name of its ``_target_``."""
    name = cfg.backbone.get("name")
    if name is not None:
        return str(name)
    target = cfg.backbone.get("_target_")
    return str(target).rsplit(".", 1)[-1] if target else "backbone"


_CKPT_WHERE = re.compile(r"^hyper_parameters\['model_cfg'\]\['(\w+)'\]((?:\[[^\]]*\])*)\s*(?:=\s*)?")


def _run_key(problem: str) -> tuple[str | None, str]:
    """A checkpoint reader's ``hyper_parameters['model_cfg']['backbone']['act'] holds ...`` as this run's key
    and problem: ``("backbone.act", "holds ...")``; ``(None, problem)`` when it names no such key."""
    m = _CKPT_WHERE.match(problem)
    if m is None:
        return None, problem
    key = m.group(1)
    for item in re.findall(r"\[([^\]]*)\]", m.group(2)):
        key += f"[{item}]" if item.isdigit() else f".{item.strip(chr(39)).strip(chr(34))}"
    return key, problem[m.end():]


def _plain_part(cfg: DictConfig, part: str) -> dict | None:
    """``cfg.<part>`` (backbone / aggregator) as a resolved plain dict; None when it is not a mapping or a value
    does not resolve (building the network says so then)."""
    node = cfg.get(part)
    if not isinstance(node, DictConfig):
        return None
    try:
        return OmegaConf.to_container(node, resolve=True)
    except OmegaConfBaseException:
        return None


def _check_model_targets(cfg: DictConfig) -> None:
    """The backbone and aggregator configs follow the rule every reader of this run's checkpoint applies
    (:func:`src.models.place_model._check_checkpoint_targets`: a class of conf/backbone/*.yaml or
    conf/aggregator/*.yaml, no nested ``_target_``, none of Hydra's ``_partial_`` / ``_recursive_`` /
    ``_args_`` / ``_convert_`` keys). Said before any work: the run itself would train to the end, and then
    src.evaluate, src.export, src.retrieve and torch.hub would all refuse its checkpoint."""
    from src.models.place_model import _check_checkpoint_targets

    parts = ("backbone", "aggregator") if cfg.task.name == "finetune" else ("backbone",)
    for part in parts:
        plain = _plain_part(cfg, part)
        if plain is None:
            continue
        try:
            _check_checkpoint_targets(None, part, plain)
        except DataError as exc:
            key, problem = _run_key(str(exc.problem))
            raise DataError(None, f"{key or part}: {problem}; this run's checkpoint would be refused by every reader "
                                  f"(src.evaluate, src.export, src.retrieve, torch.hub), so it does not start: give "
                                  f"the {part} class plain options and build the module inside it "
                                  f"(src/models/backbones/base.py)") from None


_WEIGHT_SOURCES = ("pretrained", "weights", "init_from")  # replaced by the checkpoint's own weights on resume
_UNSET = object()


def _stored_model(info: dict) -> dict[str, Any]:
    """``{part: config}`` the checkpoint was trained with: ``model_cfg``'s backbone and aggregator
    (fine-tuning), ``backbone_cfg`` (pretraining); the parts that are no mapping are left out."""
    hp = info["ckpt"].get("hyper_parameters") or {}
    if not isinstance(hp, Mapping):
        return {}
    if info["kind"] == "finetune":
        mc = hp.get("model_cfg") or {}
        stored = {p: mc.get(p) for p in ("backbone", "aggregator")} if isinstance(mc, Mapping) else {}
    else:
        stored = {"backbone": hp.get("backbone_cfg")}
    return {p: dict(c) for p, c in stored.items() if isinstance(c, Mapping)}


def _comparable(part: str, c: Mapping) -> dict[str, Any]:
    """``c`` without what does not make the network: the label ``name`` (compared by check_checkpoint) and,
    for the backbone, its weight sources; the old single factory's config as its backbone's own class."""
    from src.models.place_model import LEGACY_BACKBONE_FACTORY, LEGACY_BACKBONE_TARGETS

    out = dict(c)
    if part == "backbone":
        if out.get("_target_") == LEGACY_BACKBONE_FACTORY and out.get("name") in LEGACY_BACKBONE_TARGETS:
            out["_target_"] = LEGACY_BACKBONE_TARGETS[out["name"]]
        for k in ("name", *_WEIGHT_SOURCES):
            out.pop(k, None)
    return out


def _first_difference(old: Any, new: Any, key: str) -> tuple[str, Any, Any] | None:
    """``(key, old value, new value)`` of the first option that differs (``_target_`` first; an absent key
    and null are the same), else None."""
    if isinstance(old, Mapping) and isinstance(new, Mapping):
        keys = list(dict.fromkeys(["_target_", *old, *new]))
        for k in keys:
            a, b = old.get(k, _UNSET), new.get(k, _UNSET)
            if a in (None, _UNSET) and b in (None, _UNSET):
                continue
            found = _first_difference(a, b, f"{key}.{k}")
            if found is not None:
                return found
        return None
    if isinstance(old, (list, tuple)) and isinstance(new, (list, tuple)):
        return None if len(old) == len(new) and all(
            _first_difference(a, b, key) is None for a, b in zip(old, new)) else (key, old, new)
    same = old is not _UNSET and new is not _UNSET and type(old) is type(new) or (
        isinstance(old, (int, float)) and isinstance(new, (int, float))
        and not isinstance(old, bool) and not isinstance(new, bool))
    return None if same and old == new else (key, old, new)


def _shown(v: Any) -> str:
    """A value as a command-line override writes it."""
    import json

    if isinstance(v, str):
        return v
    return json.dumps(v, separators=(",", ":"), default=str)


def _group_choice(part: str, target: Any) -> str | None:
    """The ``conf/<part>/<name>.yaml`` whose ``_target_`` is ``target`` (one only), e.g. ``gem``."""
    root = Path(__file__).resolve().parents[2] / "conf" / part
    names = []
    for f in sorted(root.glob("*.yaml")):
        try:
            if OmegaConf.load(f).get("_target_") == target:
                names.append(f.stem)
        except Exception:  # noqa: BLE001 - an unreadable config names no class
            continue
    return names[0] if len(names) == 1 else None


def _check_resumed_model(cfg: DictConfig, info: dict) -> None:
    """Resuming (``ckpt_path``) continues the checkpoint's network, its weights and its optimiser state: the
    run must build the same one. Its backbone options (all but ``name`` and the weight sources ``pretrained``,
    ``weights``, ``init_from``, which the checkpoint's weights replace) and, for fine-tuning, its aggregator
    are compared with those the checkpoint was trained with (``hyper_parameters['model_cfg']``, or
    ``['backbone_cfg']`` of a pretraining checkpoint); the first differing key is one line. Else Lightning
    stopped on a state_dict (or optimiser param-group) mismatch with a traceback, its run folder left."""
    path = cfg.ckpt_path
    for part, old in _stored_model(info).items():
        new = _plain_part(cfg, part)
        if new is None:
            continue
        old, new = _comparable(part, old), _comparable(part, new)
        if part == "aggregator" and (old.get("dim") is None or new.get("dim") is None):
            old.pop("dim", None)  # null: filled from the backbone's out_channels (build_place_model)
            new.pop("dim", None)
        found = _first_difference(old, new, part)
        if found is None:
            continue
        key, a, b = found
        choice = _group_choice(part, a) if key == f"{part}._target_" else None
        if choice is not None:
            fix = f"{part}={choice}"
        elif a is _UNSET:
            fix = f"~{key}"
        else:
            fix = f"{'+' if b is _UNSET else ''}{key}={_shown(a)}"
        new_run = ("start a new run from its backbone weights with backbone.init_from=<the checkpoint> (no ckpt_path)"
                   if part == "aggregator" else "start a new run (no ckpt_path)")
        was, has = (f"no {key}" if v is _UNSET else f"{key}={_shown(v)}" for v in (a, b))
        raise DataError(path, f"ckpt_path: the checkpoint was trained with {was}, this run has {has}: resuming "
                              f"continues the checkpoint's network and optimiser state; "
                              f"resume with {fix}, or {new_run}")


def _check_metrics_file(cfg: DictConfig) -> None:
    """``metrics_file`` (written after fit and test, :func:`src.training.pipeline.run`, relative to the run folder)
    can be written: not a folder, device or FIFO, under a writable folder. Said before any work: otherwise the
    run would end, after training, on the write, and its run folder would be removed."""
    name = cfg.get("metrics_file")
    if name in (None, ""):
        return
    out_dir = OmegaConf.select(cfg, "paths.output_dir", default=None, throw_on_resolution_failure=False)
    check_writable((Path(str(out_dir)) if out_dir is not None else Path()) / str(name), "metrics_file")


def _check_task_options(cfg: DictConfig, prefix: str) -> None:
    """The options of a task config (``task``, or ``pretrain_stage.task`` for the stage before
    fine-tuning) that both tasks share: image size, batches, optimiser, schedule, augmentation."""
    check_size(cfg, f"{prefix}.image_size", min_side=32)
    dm, mod = f"{prefix}.datamodule", f"{prefix}.module"
    _check_datamodule_options(cfg, prefix)
    check_int(cfg, f"{dm}.batch_size", lo=1)
    check_int(cfg, f"{dm}.num_workers", lo=0)
    _check_optimizer_name(cfg, f"{mod}.optimizer")
    if OmegaConf.select(cfg, f"{mod}.optimizer.lr") is not None:
        check_float(cfg, f"{mod}.optimizer.lr", lo=0.0, lo_open=True)
    if OmegaConf.select(cfg, f"{mod}.optimizer.weight_decay") is not None:
        check_float(cfg, f"{mod}.optimizer.weight_decay", lo=0.0)
    if OmegaConf.select(cfg, f"{mod}.optimizer.momentum") is not None:
        check_float(cfg, f"{mod}.optimizer.momentum", lo=0.0, hi=1.0)
    if OmegaConf.select(cfg, f"{mod}.aggregator_lr_mult") is not None:
        check_float(cfg, f"{mod}.aggregator_lr_mult", lo=0.0, lo_open=True)
    if OmegaConf.select(cfg, f"{mod}.scheduler.step_size") is not None:
        check_int(cfg, f"{mod}.scheduler.step_size", lo=1)
    if OmegaConf.select(cfg, f"{mod}.scheduler.gamma") is not None:
        check_float(cfg, f"{mod}.scheduler.gamma", lo=0.0, lo_open=True)
    _check_augment(cfg, f"{dm}.augment", f"{prefix}.image_size")


def _schedule_takes_total_steps(node) -> str | None:
    """The name of the schedule config ``node`` when it is given the run's optimiser-step count
    (``total_steps``, injected by :meth:`~src.training.finetune_module.FinetuneModule.configure_optimizers`
    into any factory that takes it): ``make_scheduler`` with ``name: cosine``, ``OneCycleLR``, ...; else None."""
    import inspect

    from hydra.utils import get_object

    from src.training.optim import make_scheduler

    target = node.get("_target_") if isinstance(node, DictConfig) else None
    if not isinstance(target, str):
        return None
    if target == f"{make_scheduler.__module__}.{make_scheduler.__name__}":
        name = node.get("name", "step")
        return f"name={name}" if isinstance(name, str) and name.lower() == "cosine" else None
    try:
        params = inspect.signature(get_object(target)).parameters
    except Exception:  # noqa: BLE001 - a target that cannot be imported or inspected: instantiating it says why
        return None
    return target.rsplit(".", 1)[-1] if "total_steps" in params else None


def _check_schedule_length(cfg: DictConfig, task: str, t: str, shown: str = "") -> None:
    """The learning-rate schedule has a length: a per-step schedule (``total_steps``, fine-tuning) needs
    a bounded run (the step count of ``trainer.max_epochs=-1`` without ``max_steps`` is infinite), and an
    epoch schedule's ``T_max`` (``CosineAnnealingLR``, task=pretrain: ``T_max: ${trainer.max_epochs}``)
    must be >= 1 epoch (T_max=-1 alternates the lr between 0 and its base value every epoch).
    ``shown`` prefixes the keys in the message (``pretrain_stage.`` for the stage's config)."""
    key = f"{task}.module.scheduler"
    node = OmegaConf.select(cfg, key)
    if not isinstance(node, DictConfig):
        return
    max_epochs = OmegaConf.select(cfg, f"{t}.max_epochs")
    max_steps = OmegaConf.select(cfg, f"{t}.max_steps")
    unbounded = max_epochs == -1 and max_steps in (None, -1) and not OmegaConf.select(cfg, f"{t}.fast_dev_run")
    name = _schedule_takes_total_steps(node) if cfg.task.name == "finetune" else None
    if name is not None and unbounded:
        raise DataError(None, f"{shown}{key} ({name}) is stepped over the run's optimiser steps, but "
                              f"{shown}{t}.max_epochs=-1 without {shown}{t}.max_steps sets no end: set "
                              f"{shown}{t}.max_epochs >= 0 or {shown}{t}.max_steps")
    if "T_max" in node:
        t_max = OmegaConf.select(cfg, f"{key}.T_max")
        if isinstance(t_max, bool) or not isinstance(t_max, int):
            raise DataError(None, f"{shown}{key}.T_max={t_max!r}: expected an integer number of epochs >= 1")
        if t_max < 1 and max_epochs != 0:
            raw = OmegaConf.to_container(node, resolve=False).get("T_max")
            src = f" (from {raw})" if isinstance(raw, str) and raw.startswith("${") else ""
            raise DataError(None, f"{shown}{key}.T_max={t_max}{src}: the cosine schedule needs a length of >= 1 "
                                  f"epoch; a run bounded by {shown}{t}.max_steps alone ({shown}{t}.max_epochs=-1) "
                                  f"must set {shown}{key}.T_max to its number of epochs")


def check_batch_limits(cfg: DictConfig, dm) -> None:
    """Before the k-means init and any training: a ``trainer.limit_{train,val,test}_batches`` fraction that
    covers less than one batch of its loader (Lightning refuses it only inside ``fit``/``test``). One
    process's batch counts (under DDP each process has fewer, and Lightning's refusal is one line too,
    :func:`src.training.pipeline.run`)."""
    import math

    t = "trainer"
    if OmegaConf.select(cfg, f"{t}.fast_dev_run") or OmegaConf.select(cfg, f"{t}.overfit_batches"):
        return  # Lightning replaces the limits
    counts = {}
    if "train" in dm.sources:
        n = len(dm.train_queries())
        counts["train"] = (math.ceil(n / dm.batch_size), f"{n} training queries in batches of {dm.batch_size}")
    for split in ("val", "test"):
        if dm.sources.get(split) is not None and (split == "val" or cfg.get("test") or cfg.get("test_before_fit")):
            src = dm.source(split)
            n = len(src.db_paths) + len(src.q_paths)
            counts[split] = (math.ceil(n / dm.eval_batch_size),
                             f"{n} {split} images in batches of {dm.eval_batch_size}")
    for split, (n_batches, what) in counts.items():
        limit = OmegaConf.select(cfg, f"{t}.limit_{split}_batches")
        if isinstance(limit, float) and 0.0 < limit and n_batches > 0 and int(n_batches * limit) == 0:
            least = math.ceil(1e4 / n_batches) / 1e4
            raise DataError(None, f"{t}.limit_{split}_batches={limit} covers less than one of the {n_batches} "
                                  f"{split} batches ({what}): use at least {least:g}, or an integer number of batches")


def _check_datamodule_options(cfg: DictConfig, prefix: str) -> None:
    """Every option of ``{prefix}.datamodule`` is a keyword of its ``_target_`` (else a TypeError
    traceback once the dataset is prepared): ``debug=overfit`` caps ``max_train_queries``, which only
    fine-tuning's data module has."""
    import inspect

    from hydra.utils import get_object

    key = f"{prefix}.datamodule"
    node = OmegaConf.select(cfg, key)
    target = node.get("_target_") if isinstance(node, DictConfig) else None
    if not isinstance(target, str):
        return
    try:
        params = inspect.signature(get_object(target)).parameters
    except Exception:  # noqa: BLE001 - a target that cannot be imported or inspected: instantiating it says why
        return
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    unknown = sorted(str(k) for k in node if not str(k).startswith("_") and str(k) not in params)
    if not unknown:
        return
    cls = target.rsplit(".", 1)[-1]
    if prefix == "task" and "max_train_queries" in unknown and _debug_choice() == "overfit":
        raise DataError(None, f"debug=overfit is for task=finetune: it sets {key}.max_train_queries, which "
                              f"task={cfg.task.name}'s data module ({cls}) does not take; for task={cfg.task.name} "
                              f"add ~{key}.max_train_queries to the command line")
    valid = sorted(k for k, p in params.items()  # those without a default come from the code (sources, ...)
                   if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.default is not p.empty)
    raise DataError(None, f"{key}: unknown option(s) {', '.join(unknown)} of {cls} (valid: {', '.join(valid)})")


def _debug_choice() -> str | None:
    """The selected ``debug=`` config of this Hydra run (None outside one)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        return HydraConfig.get().runtime.choices.get("debug")
    except Exception:  # noqa: BLE001 - not inside a Hydra run
        return None


def _check_optimizer_name(cfg: DictConfig, key: str) -> None:
    """``name`` of :func:`~src.training.optim.make_optimizer` is a key of its ``OPTIMIZERS`` (any case)."""
    from src.training.optim import OPTIMIZERS, make_optimizer

    if OmegaConf.select(cfg, f"{key}._target_") != f"{make_optimizer.__module__}.{make_optimizer.__name__}":
        return  # another optimiser factory: its own arguments
    name = OmegaConf.select(cfg, f"{key}.name")
    if name is None:
        return  # make_optimizer's default
    if not isinstance(name, str) or name.lower() not in OPTIMIZERS:
        raise DataError(None, f"{key}.name={name!r}: expected one of {', '.join(sorted(OPTIMIZERS))}")


def _check_mapping(key: str, value, what: str, allowed: set[str], build) -> None:
    """``value`` of ``key``: null, or a mapping of the ``allowed`` options that ``build(options)`` takes
    (built once here, so a bad value is named before any work); ``what`` names them in the error."""
    if value is None:
        return
    if not isinstance(value, DictConfig):
        raise DataError(None, f"{key}={_plain(value)!r}: expected null or a mapping of {what}")
    unknown = sorted(set(value) - allowed)
    if unknown:
        raise DataError(None, f"{key}: unknown option(s) {', '.join(map(str, unknown))} "
                              f"(valid: {', '.join(sorted(allowed))})")
    try:
        build(OmegaConf.to_container(value, resolve=True))
    except (ValueError, TypeError) as exc:
        raise DataError(None, f"{key}={_plain(value)}: {exc}") from None


def _check_augment(cfg: DictConfig, key: str, size_key: str) -> None:
    """``augment``: null or a mapping of :func:`~src.data.augment.make_train_transform` options
    (:func:`~src.data.augment.augment_option_names`) with values it takes."""
    from src.data.augment import augment_option_names, make_train_transform

    size = OmegaConf.select(cfg, size_key)
    _check_mapping(key, OmegaConf.select(cfg, key), f"augmentation options (e.g. {key}={{}} for the defaults)",
                   augment_option_names(), lambda opts: make_train_transform(tuple(size), opts))


def _check_input_norm(cfg: DictConfig) -> None:
    """``input_norm``: null or a mapping of :class:`~src.data.augment.InstanceColourNorm`'s keywords
    ({} = its defaults), with values it takes."""
    import inspect

    from src.data.augment import InstanceColourNorm

    allowed = set(inspect.signature(InstanceColourNorm.__init__).parameters) - {"self"}
    _check_mapping("input_norm", cfg.get("input_norm"), "InstanceColourNorm options (input_norm={} for its defaults)",
                   allowed, lambda opts: InstanceColourNorm(**opts))


def _plain(v):
    return OmegaConf.to_container(v, resolve=True) if OmegaConf.is_config(v) else v


def _check_lightning_flags(cfg: DictConfig, t: str) -> None:
    """``precision``, ``accelerator`` and ``strategy`` of the trainer ``t`` against what Lightning
    accepts (its own lists): else the Trainer would fail only once the data is prepared and the
    network initialised. Whether the accelerator's device is on this machine is not checked here
    (the paper's configs validate on any machine); the Trainer says it (stages.make_trainer)."""
    from typing import get_args

    from lightning.pytorch.accelerators import AcceleratorRegistry
    from lightning.pytorch.strategies import StrategyRegistry

    precision = OmegaConf.select(cfg, f"{t}.precision")
    if precision is not None:
        try:  # the values Lightning's Trainer checks precision against
            from lightning.fabric.connector import _PRECISION_INPUT_INT, _PRECISION_INPUT_STR, _PRECISION_INPUT_STR_ALIAS

            allowed = get_args(_PRECISION_INPUT_STR) + get_args(_PRECISION_INPUT_INT) + get_args(_PRECISION_INPUT_STR_ALIAS)
        except ImportError:  # another Lightning: its Trainer says it (stages.make_trainer)
            allowed = None
        if allowed is not None and (isinstance(precision, bool) or precision not in allowed):
            raise DataError(None, f"{t}.precision={precision!r}: expected one of "
                                  f"{', '.join(dict.fromkeys(str(a) for a in allowed))}")
    accel = OmegaConf.select(cfg, f"{t}.accelerator")
    if accel is not None:
        names = sorted(AcceleratorRegistry.available_accelerators())
        check_choice(cfg, f"{t}.accelerator", ["auto", "gpu", *names])
    strategy = OmegaConf.select(cfg, f"{t}.strategy")
    if isinstance(strategy, str):
        check_choice(cfg, f"{t}.strategy", ["auto", *StrategyRegistry.available_strategies()])


def check_devices_present(cfg: DictConfig) -> None:
    """One line, before any work, when a trainer's ``accelerator`` names a device this machine does not
    have (``trainer=gpu`` on a CPU machine failed only once the city was prepared and the network built).
    Separate from :func:`validate_train`, which the paper's GPU configs pass on any machine."""
    from lightning.pytorch.accelerators import AcceleratorRegistry

    for t in ("trainer", "pretrain_stage.trainer"):
        accel = OmegaConf.select(cfg, f"{t}.accelerator")
        if not isinstance(accel, str) or accel in ("auto", "cpu"):
            continue
        names = ["cuda", "mps"] if accel == "gpu" else [accel]
        ok = False
        for name in names:
            if name in AcceleratorRegistry:
                try:
                    ok = ok or bool(AcceleratorRegistry[name]["accelerator"].is_available())
                except Exception:  # an accelerator plugin that cannot say: leave it to the Trainer
                    ok = True
        if not ok:
            raise DataError(None, f"{t}.accelerator={accel}: no such device on this machine "
                                  f"(use trainer=cpu, or trainer.accelerator=auto)")


def _check_frozen_layers_are_loaded(cfg: DictConfig) -> None:
    """``backbone.trainable_from`` may only freeze layers that get weights: ImageNet ones
    (``pretrained``, ``weights``), a checkpoint's (``init_from``, resuming with ``ckpt_path``) or,
    for fine-tuning, the pretraining stage's. Frozen at their random initialisation they would
    stay noise for the whole run (VGG16's ``trainable_from: conv5`` without ImageNet weights)."""
    bb = cfg.backbone
    spec = bb.get("trainable_from")
    if spec is None or bb.get("pretrained") or bb.get("weights") or bb.get("init_from") or cfg.get("ckpt_path"):
        return
    if cfg.task.name == "finetune" and OmegaConf.select(cfg, "pretrain_stage.task.module") is not None:
        return  # the stage's weights become backbone.init_from (the stage itself trains every layer)
    import torch
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        with torch.device("meta"):  # the layer names only: no memory, no initialisation cost
            net = instantiate(OmegaConf.to_container(bb, resolve=True))
        frozen = net.layer_names()[: net.resolve_layer_index(spec)]
    except (InstantiationException, ValueError, KeyError, TypeError):
        return  # a bad option: building the network reports it (stages._network)
    if frozen:
        span = frozen[0] if len(frozen) == 1 else f"{frozen[0]} .. {frozen[-1]}"
        layers = f"{len(frozen)} layer{'s' if len(frozen) > 1 else ''}"
        stage = ", no pretrain_stage" if cfg.task.name == "finetune" else ""
        raise DataError(None, f"backbone.trainable_from={spec} freezes {layers} of {backbone_label(cfg)} ({span}) "
                              f"that nothing loads (backbone.pretrained=false, no backbone.weights or init_from"
                              f"{stage}): they would stay at their random initialisation; set "
                              f"backbone.trainable_from=null or give the backbone weights")


def _check_finetune_splits(cfg: DictConfig) -> None:
    """Fine-tuning mines triplets in the data's ``train`` split: a test-only set (Tokyo 24/7) cannot train."""
    splits = cfg.data.get("splits") or {}
    have = sorted(k for k, v in splits.items() if v is not None)
    if "train" not in have:
        raise DataError(None, f"task=finetune: data={cfg.data.name} has no train split (its splits: "
                              f"{', '.join(have) or 'none'}); fine-tune on a dataset with one (data=pitts30k, "
                              f"data=synthetic, ...) and evaluate on this one with python -m src.evaluate")


_RECALL_KEY = re.compile(r"^(?:val|test)/(?:[^/]+/)?R@(\d+)$")


def _check_monitored_recall(cfg: DictConfig) -> None:
    """Every monitored ``val/R@N`` (``task.monitor``, the callbacks' ``monitor``: the best checkpoint,
    early stopping) needs N in ``task.module.recall_ns``, else the run fails after its first epoch."""
    ns = [int(n) for n in OmegaConf.select(cfg, "task.module.recall_ns")]
    keys = [("task.monitor", OmegaConf.select(cfg, "task.monitor"))]
    for name, cb in (cfg.get("callbacks") or {}).items():
        if isinstance(cb, DictConfig) and cb.get("monitor") is not None:
            keys.append((f"callbacks.{name}.monitor", cb.monitor))
    for key, monitor in keys:
        m = _RECALL_KEY.match(str(monitor)) if monitor is not None else None
        if m and int(m.group(1)) not in ns:
            raise DataError(None, f"task.module.recall_ns={ns} has no {m.group(1)}, but {key}={monitor} needs it "
                                  f"(add {m.group(1)} to recall_ns or monitor one of "
                                  f"{', '.join(f'val/R@{n}' for n in ns)})")


def validate_eval(cfg: DictConfig) -> tuple[Path, dict]:
    """Every option of ``src.evaluate`` and the checkpoint's kind, before any work.

    Returns the JSON output path and the checkpoint's :func:`~src.utils.validate.checkpoint_info`.
    """
    info = check_checkpoint(cfg.ckpt_path, "ckpt_path", kinds=("finetune",),
                            hint=": evaluation needs a place model (fine-tune a pretraining checkpoint first with "
                                 "python -m src.train backbone.init_from=CKPT)")
    check_size(cfg, "image_size", allow_none=True)
    check_size(cfg, "query_resize", allow_none=True, allow_int=True)
    check_int(cfg, "batch_size", lo=1)
    check_int(cfg, "num_workers", lo=0)
    check_int(cfg, "pca_dim", lo=1, allow_none=True)
    check_int_list(cfg, "recall_ns", lo=1)
    check_device(cfg)
    check_choice(cfg, "search", ("auto", "torch", "numpy", "faiss"))
    check_choice(cfg, "on_error", ("raise", "skip"))
    check_bool(cfg, "log_tensorboard", default=False)   # a string such as no is an error, not true
    splits = cfg.data.get("splits") or {}
    if cfg.split not in splits:
        raise DataError(None, f"split={cfg.split}: data={cfg.data.name} has no such split (available: {sorted(splits)})")
    out = Path(str(cfg.output)) if cfg.get("output") else Path(str(cfg.paths.output_dir)) / "results.json"
    if out.suffix.lower() != ".json":
        raise DataError(out, "output: expected a .json path (a markdown table is written next to it)")
    check_writable(out, "output")
    return out, info
