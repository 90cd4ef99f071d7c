"""Optimiser and learning-rate schedule factories for configs: one ``name`` key picks the torch optimiser
(schedule), and only the arguments it takes are passed (so switching ``sgd`` -> ``adam`` or ``step`` ->
``cosine`` needs no key removal)."""
from __future__ import annotations

import math
from typing import Iterable, Sequence

import torch

OPTIMIZERS = {"sgd": torch.optim.SGD, "adam": torch.optim.Adam, "adamw": torch.optim.AdamW}


def make_optimizer(params: Iterable[torch.nn.Parameter], name: str = "sgd", lr: float = 1e-4,
                   momentum: float = 0.9, weight_decay: float = 0.0, nesterov: bool = False,
                   betas: Sequence[float] = (0.9, 0.999)) -> torch.optim.Optimizer:
    """``sgd`` (lr, momentum, weight_decay, nesterov), ``adam`` / ``adamw`` (lr, betas, weight_decay)."""
    key = name.lower()
    if key not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer '{name}' (choose from {sorted(OPTIMIZERS)})")
    if key == "sgd":
        return torch.optim.SGD(params, lr=lr, momentum=momentum, weight_decay=weight_decay, nesterov=nesterov)
    return OPTIMIZERS[key](params, lr=lr, betas=tuple(betas), weight_decay=weight_decay)


SCHEDULERS = ("step", "cosine")


def make_scheduler(optimizer: torch.optim.Optimizer, name: str = "step", step_size: int = 5, gamma: float = 0.5,
                   warmup_frac: float = 0.0, min_lr_frac: float = 0.0,
                   total_steps: int | None = None) -> torch.optim.lr_scheduler.LRScheduler:
    """Learning-rate schedule by ``name``, with only the arguments that schedule takes (as :func:`make_optimizer`).

    ``step``: :class:`~torch.optim.lr_scheduler.StepLR` (``step_size`` epochs, ``gamma``), stepped per epoch.
    ``cosine``: per optimiser step, a linear warm-up over the first ``warmup_frac`` of ``total_steps``
    (from 1/(warm-up steps) of each group's lr up to it), then a cosine decay to ``min_lr_frac`` x the lr;
    :class:`~src.training.finetune_module.FinetuneModule` passes ``total_steps`` (the trainer's estimated
    stepping batches). The returned scheduler's ``interval`` attribute says how Lightning must step it.
    """
    key = name.lower()
    if key not in SCHEDULERS:
        raise ValueError(f"unknown scheduler '{name}' (choose from {list(SCHEDULERS)})")
    if key == "step":
        sched = torch.optim.lr_scheduler.StepLR(optimizer, step_size=int(step_size), gamma=float(gamma))
        sched.interval = "epoch"
        return sched
    if total_steps is None or int(total_steps) < 1:
        raise ValueError(f"scheduler 'cosine' needs total_steps >= 1, got {total_steps}")
    if not 0.0 <= float(warmup_frac) < 1.0 or not 0.0 <= float(min_lr_frac) <= 1.0:
        raise ValueError(f"scheduler 'cosine': warmup_frac must lie in [0, 1) and min_lr_frac in [0, 1], got "
                         f"{warmup_frac}, {min_lr_frac}")
    total = int(total_steps)
    warm = int(round(float(warmup_frac) * total))
    floor = float(min_lr_frac)

    def factor(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        t = min(1.0, (step - warm) / max(1, total - warm))
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * t))

    sched = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
    sched.interval = "step"
    return sched
