"""BatchNorm recalibration (bn_mode=recalibrate): which images set the running statistics."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from src.data.datamodules import VPRDataModule
from src.data.sources import PlaceSource
from src.training.batchnorm import recalibrate_batchnorm


class _Model(torch.nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.backbone = torch.nn.Sequential(torch.nn.BatchNorm2d(3))


def _grey_images(folder, name: str, value: int, n: int) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = folder / f"{name}_{i:03d}.png"
        Image.fromarray(np.full((8, 8, 3), value, np.uint8)).save(p)
        paths.append(str(p))
    return paths


@pytest.fixture
def dm(tmp_path) -> VPRDataModule:
    db = _grey_images(tmp_path / "db", "db", 40, 20)        # dark database images
    q = _grey_images(tmp_path / "q", "q", 220, 20)          # bright query images
    src = PlaceSource("toy_train", db, q, np.zeros((20, 2)), np.zeros((20, 2)))
    return VPRDataModule({"train": src}, image_size=(8, 8), eval_batch_size=8)


def _mean_of(value: int) -> float:
    # ImageNet normalisation of the red channel (what the data module feeds the network)
    return (value / 255.0 - 0.485) / 0.229


@pytest.mark.parametrize("frac, expected", [(0.0, _mean_of(40)), (1.0, _mean_of(220)),
                                            (0.5, 0.5 * (_mean_of(40) + _mean_of(220)))])
def test_running_mean_comes_from_the_chosen_share_of_queries(dm, frac, expected):
    model = _Model().train()
    assert recalibrate_batchnorm(model, dm, num_images=16, seed=0, query_frac=frac) == 1
    bn = model.backbone[0]
    assert bn.running_mean[0].item() == pytest.approx(expected, abs=1e-4)
    spread = bn.running_var[0].item()
    assert (spread > 1.0) if frac == 0.5 else (spread == pytest.approx(0.0, abs=1e-4))  # mixed vs uniform
    assert model.training and bn.momentum == 0.1                       # mode and momentum restored


def test_frozen_batchnorm_keeps_its_statistics(dm):
    model = _Model()
    bn = model.backbone[0]
    for p in bn.parameters():
        p.requires_grad_(False)
    before = bn.running_mean.clone()
    assert recalibrate_batchnorm(model, dm, num_images=16, query_frac=0.5) == 0
    assert torch.equal(bn.running_mean, before)


def test_query_share_outside_unit_interval_is_rejected(dm):
    with pytest.raises(ValueError, match="query_frac"):
        recalibrate_batchnorm(_Model(), dm, num_images=16, query_frac=1.5)
