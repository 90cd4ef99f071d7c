"""FinetuneModule: NetVLAD learning-rate group and per-condition recall (no Trainer needed)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch

from src.training.finetune_module import FinetuneModule
from src.training.optim import make_optimizer

MODEL_CFG = {"backbone": {"_target_": "src.models.backbones.build_backbone", "name": "msgc",
                          "stem_channels": [8, 8, 16], "widths": [16, 16, 32, 32], "strides": [1, 2, 1, 2],
                          "expansions": [1, 1, 1, 1], "groups": 4},
             "aggregator": {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}}


def _module(**kw) -> FinetuneModule:
    opt = lambda params: make_optimizer(params, name="adam", lr=1e-4)  # noqa: E731
    return FinetuneModule(MODEL_CFG, optimizer=opt, scheduler=None, **kw)


def test_aggregator_gets_its_own_learning_rate():
    m = _module(aggregator_lr_mult=10.0)
    opt = m.configure_optimizers()
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([1e-4, 1e-3])
    head = {id(p) for p in m.model.aggregator.parameters()}
    assert {id(p) for p in opt.param_groups[1]["params"]} == head
    assert not head & {id(p) for p in opt.param_groups[0]["params"]}
    n_all = sum(1 for p in m.model.parameters() if p.requires_grad)
    assert sum(len(g["params"]) for g in opt.param_groups) == n_all
    # default: one group, one rate (the NetVLAD protocol)
    assert len(_module().configure_optimizers().param_groups) == 1


def test_recall_by_condition_splits_the_queries():
    m = _module()
    src = SimpleNamespace(q_conditions=["day", "night", "day", "night", "sunset"])
    correct = torch.zeros(5, 25, dtype=torch.bool)
    correct[0, 0] = True   # day: hit at rank 1
    correct[2, 7] = True   # day: hit at rank 8
    correct[3, 3] = True   # night: hit at rank 4
    rec = m._recall_by_condition(src, correct, np.arange(5))
    assert rec["day"]["R@1"] == 50.0 and rec["day"]["R@10"] == 100.0
    assert rec["night"]["R@1"] == 0.0 and rec["night"]["R@5"] == 50.0
    assert rec["sunset"]["R@25"] == 0.0
    assert m._recall_by_condition(SimpleNamespace(q_conditions=None), correct, np.arange(5)) == {}
