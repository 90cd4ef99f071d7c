"""Optimiser factory for configs: one ``name`` key picks the torch optimiser, and only the
arguments that optimiser takes are passed (so switching ``sgd`` -> ``adam`` needs no key removal)."""
from __future__ import annotations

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
