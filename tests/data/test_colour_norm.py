"""InstanceColourNorm (the model's input_norm): per-image channel standardisation; the removed
task.datamodule.colour_norm switch fails with a pointer to input_norm."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from src.data.augment import InstanceColourNorm
from src.data.datamodules import VPRDataModule
from src.data.images import IMAGENET_MEAN, IMAGENET_STD
from src.data.sources import PlaceSource
from src.utils.errors import DataError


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


def test_datamodule_colour_norm_is_removed_with_a_pointer_to_input_norm():
    """The data-module switch normalised training/validation images only, so src.evaluate / src.retrieve /
    src.localize read the model's images differently; setting it is now one clear error."""
    src = PlaceSource("toy_train", ["a.png"], ["b.png"], np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(DataError, match=r"task.datamodule.colour_norm was removed.*input_norm") as err:
        VPRDataModule({"train": src}, image_size=(16, 16), colour_norm={})
    assert "\n" not in str(err.value)
    assert not hasattr(VPRDataModule({"train": src}, image_size=(16, 16)), "colour_norm")
