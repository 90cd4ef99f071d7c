"""FinetuneModule: NetVLAD learning-rate group; model, loss and miner handed in (no Trainer needed)."""
from __future__ import annotations

from functools import partial

import pytest

from src.models.place_model import build_place_model
from src.training.finetune_module import FinetuneModule
from src.training.losses import triplet_margin_sq
from src.training.optim import make_optimizer

MODEL_CFG = {"backbone": {"_target_": "src.models.backbones.build_backbone", "name": "msgc",
                          "stem_channels": [8, 8, 16], "widths": [16, 16, 32, 32], "strides": [1, 2, 1, 2],
                          "expansions": [1, 1, 1, 1], "groups": 4},
             "aggregator": {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}}


def _module(**kw) -> FinetuneModule:
    opt = lambda params: make_optimizer(params, name="adam", lr=1e-4)  # noqa: E731
    model = build_place_model(MODEL_CFG["backbone"], MODEL_CFG["aggregator"])
    return FinetuneModule(model, MODEL_CFG, optimizer=opt, loss=partial(triplet_margin_sq, margin=0.1),
                          scheduler=None, **kw)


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


def test_objects_are_not_hyperparameters_but_model_cfg_is():
    m = _module()
    assert dict(m.hparams["model_cfg"]) == MODEL_CFG          # checkpoints stay self-describing
    for name in ("model", "loss", "miner", "data", "optimizer", "scheduler"):
        assert name not in m.hparams


def test_without_data_or_miner_it_says_what_is_missing():
    m = _module()
    with pytest.raises(ValueError, match="FinetuneModule\\(data=...\\)"):
        m.dm
    with pytest.raises(ValueError, match="FinetuneModule\\(miner=...\\)"):
        m.mine([0])


def test_a_per_step_schedule_gets_the_trainers_step_count_and_interval():
    from types import SimpleNamespace

    from src.training.optim import make_scheduler

    m = _module(aggregator_lr_mult=10.0)
    m.scheduler_factory = partial(make_scheduler, name="cosine", warmup_frac=0.25)
    m._trainer = SimpleNamespace(estimated_stepping_batches=8)
    conf = m.configure_optimizers()
    assert conf["lr_scheduler"]["interval"] == "step"
    sched, opt = conf["lr_scheduler"]["scheduler"], conf["optimizer"]
    assert [g["lr"] for g in opt.param_groups] == pytest.approx([5e-5, 5e-4])   # step 1 of a 2-step warm-up
    m.scheduler_factory = partial(make_scheduler, name="step", step_size=3)
    assert m.configure_optimizers()["lr_scheduler"]["interval"] == "epoch"
