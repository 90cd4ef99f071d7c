"""Review 10 (extension), B1 / B2: the k-means init before fine-tuning with an aggregator of a user.

* B1: an aggregator without clusters (GeM pooling) is skipped by the k-means init with one note, not an
  ``AttributeError: 'GeM' object has no attribute 'num_clusters'`` traceback.
* B2: ``task.netvlad_init.enabled=false`` does not also skip the first BatchNorm recalibration
  (``bn_mode=recalibrate``): the test before fine-tuning sees this data's statistics either way.
"""
from __future__ import annotations

from types import SimpleNamespace

import pytest
import torch
import torch.nn as nn
import torch.nn.functional as F
from omegaconf import OmegaConf

from src.training import stages
from src.training.netvlad_setup import init_netvlad


class GeMLike(nn.Module):
    """GeM pooling as a user would add it (conf/aggregator/gem.yaml): no clusters, no init_from_centroids."""

    def __init__(self, dim: int | None = None, p: float = 3.0) -> None:
        super().__init__()
        self.dim = int(dim or 8)
        self.p = nn.Parameter(torch.ones(1) * p)

    @property
    def output_dim(self) -> int:
        return self.dim

    def forward(self, x):
        return F.normalize(x.clamp(min=1e-6).pow(self.p).mean((-2, -1)).pow(1.0 / self.p), dim=1)


def _cfg(enabled: bool, bn_mode: str = "recalibrate", ckpt_path=None):
    return OmegaConf.create({
        "ckpt_path": ckpt_path, "seed": 0, "backbone": {"name": "tiny"}, "data": {"name": "synthetic"},
        "paths": {"cache_dir": None},
        "task": {"netvlad_init": {"enabled": enabled, "num_descriptors": 100, "num_images": 5, "cache": False},
                 "module": {"bn_mode": bn_mode, "bn_images": 8, "bn_query_frac": 0.5}}})


@pytest.fixture
def calls(monkeypatch):
    """Record the recalibrations and k-means inits init_finetune does (nothing real is run)."""
    import src.training.batchnorm as batchnorm
    import src.training.netvlad_setup as setup

    seen: list[str] = []
    monkeypatch.setattr(batchnorm, "recalibrate_batchnorm", lambda *a, **k: seen.append("recalibrate"))
    monkeypatch.setattr(setup, "init_netvlad", lambda *a, **k: seen.append("kmeans"))
    return seen


def _module(aggregator: nn.Module):
    return SimpleNamespace(model=SimpleNamespace(aggregator=aggregator))


DM = SimpleNamespace(sources={"train": object()})


def test_init_netvlad_skips_an_aggregator_without_clusters_with_one_note(capsys):
    from src.models.netvlad import NetVLAD
    from src.training.netvlad_setup import has_kmeans_init

    assert has_kmeans_init(NetVLAD(num_clusters=4, dim=8)) and not has_kmeans_init(GeMLike(8))
    model = SimpleNamespace(aggregator=GeMLike(8), backbone=nn.Identity())
    before = {k: v.clone() for k, v in model.aggregator.state_dict().items()}
    rep = init_netvlad(model, dm=None)  # the data module is not even looked at
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "k-means init skipped" in out[0] and "GeMLike" in out[0]
    assert rep == {"skipped": out[0]}
    for k, v in model.aggregator.state_dict().items():
        torch.testing.assert_close(v, before[k])


def test_init_finetune_with_gem_and_the_default_init_recalibrates_and_notes_the_skip(calls, capsys):
    timings: dict[str, float] = {}
    stages.init_finetune(_cfg(enabled=True), DM, _module(GeMLike(8)), timings)
    assert calls == ["recalibrate"]  # no k-means for GeM, no traceback
    out = capsys.readouterr().out
    assert "k-means init skipped" in out and "GeMLike" in out and "netvlad k-means init" not in timings


def test_init_finetune_with_netvlad_runs_both(calls):
    from src.models.netvlad import NetVLAD

    stages.init_finetune(_cfg(enabled=True), DM, _module(NetVLAD(num_clusters=4, dim=8)), {})
    assert calls == ["recalibrate", "kmeans"]


@pytest.mark.parametrize("bn_mode, want", [("recalibrate", ["recalibrate"]), ("train", [])])
def test_kmeans_init_off_keeps_the_batchnorm_recalibration_of_bn_mode(calls, bn_mode, want):
    from src.models.netvlad import NetVLAD

    stages.init_finetune(_cfg(enabled=False, bn_mode=bn_mode), DM, _module(NetVLAD(num_clusters=4, dim=8)), {})
    assert calls == want


def test_resuming_does_neither(calls):
    stages.init_finetune(_cfg(enabled=True, ckpt_path="last.ckpt"), DM, _module(GeMLike(8)), {})
    assert calls == []
