"""InstanceColourNorm / task.datamodule.colour_norm: per-image channel standardisation."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from src.data.augment import InstanceColourNorm
from src.data.datamodules import VPRDataModule
from src.data.images import IMAGENET_MEAN, IMAGENET_STD
from src.data.sources import PlaceSource


def _pattern(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.2, 0.8, (16, 16, 3)).astype(np.float32)


def _normalised(img01: np.ndarray) -> torch.Tensor:
    x = torch.from_numpy(img01).permute(2, 0, 1)
    return (x - torch.tensor(IMAGENET_MEAN).view(3, 1, 1)) / torch.tensor(IMAGENET_STD).view(3, 1, 1)


def test_a_tint_and_exposure_change_is_undone():
    base = _pattern()
    tinted = base * np.array([0.9, 0.5, 0.35], np.float32) * 0.4 + 0.02   # darker, warm (sunset-like)
    norm = InstanceColourNorm(eps=1e-4)
    a, b = norm(_normalised(base)), norm(_normalised(tinted))
    assert torch.allclose(a, b, atol=1e-2)
    plain_gap = (_normalised(base) - _normalised(tinted)).abs().mean()
    assert plain_gap > 0.5  # the change was large before


def test_output_has_the_target_statistics_in_0_1_units():
    mean, std = (0.3, 0.4, 0.5), (0.1, 0.2, 0.15)
    y = InstanceColourNorm(mean=mean, std=std, eps=1e-6)(_normalised(_pattern(1)))
    y01 = y * torch.tensor(IMAGENET_STD).view(3, 1, 1) + torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    assert np.allclose(y01.mean((1, 2)).numpy(), mean, atol=1e-4)
    assert np.allclose(y01.std((1, 2)).numpy(), std, atol=1e-3)


def test_a_flat_image_is_not_amplified():
    flat = np.full((16, 16, 3), 0.05, np.float32)
    y = InstanceColourNorm()(_normalised(flat))
    assert torch.isfinite(y).all() and torch.allclose(y, InstanceColourNorm().target_mean.expand_as(y))


@pytest.mark.parametrize("kw", [{"std": (0.1, 0.0, 0.1)}, {"mean": (0.1, 0.2)}, {"eps": 0.0}])
def test_bad_options_fail(kw):
    with pytest.raises(ValueError, match="colour_norm"):
        InstanceColourNorm(**kw)


def _dm(tmp_path, **kw) -> tuple[VPRDataModule, list[str]]:
    base = _pattern(2)
    paths = []
    for name, img in (("day", base), ("dusk", base * np.array([0.8, 0.45, 0.3], np.float32))):
        p = tmp_path / f"{name}.png"
        Image.fromarray((img * 255).round().astype(np.uint8)).save(p)
        paths.append(str(p))
    src = PlaceSource("toy_train", paths[:1], paths[1:], np.zeros((1, 2)), np.zeros((1, 2)))
    return VPRDataModule({"train": src}, image_size=(16, 16), **kw), paths


def test_datamodule_applies_it_to_evaluation_and_training_images(tmp_path):
    dm, paths = _dm(tmp_path, colour_norm={"eps": 1e-4})
    for train in (False, True):
        ds = dm.image_dataset(paths, train=train)
        day, dusk = ds[0][0], ds[1][0]
        assert (day - dusk).abs().mean() < 0.05, train
    plain, _ = _dm(tmp_path)
    ds = plain.image_dataset(paths)
    assert (ds[0][0] - ds[1][0]).abs().mean() > 0.5


def test_datamodule_names_the_key_of_an_unknown_option(tmp_path):
    with pytest.raises(ValueError, match="task.datamodule.colour_norm"):
        _dm(tmp_path, colour_norm={"gain": 2})
