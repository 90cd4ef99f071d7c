"""Scene-pretraining transform: condition augmentation (task.datamodule.augment) comes on top of the
random crop, horizontal flip and colour jitter, it does not replace them."""
from __future__ import annotations

import numpy as np
import torch
from torchvision.transforms import v2

from src.data.augment import ConditionAugment
from src.data.datamodules import ClassificationDataModule

#: ConditionAugment options that make it the identity (tests/data/test_augment.py)
IDENTITY = {"p_night": 0.0, "p_sunset": 0.0, "exposure_std": 0.0, "wb_std": 0.0, "gamma": (1.0, 1.0),
            "blur_prob": 0.0, "noise_max": 0.0, "night_noise_max": 0.0, "occluder_prob": 0.0}


class _Scenes(torch.utils.data.Dataset):
    classes = ["a"]

    def __init__(self, split, transform):
        self.transform = transform


def _train_transform(**kw):
    dm = ClassificationDataModule(_Scenes, image_size=(32, 32), **kw)
    return dm.dataset("train").transform


def _ops(tf) -> list[type]:
    return [type(op) for op in tf.transforms]


def test_condition_augment_keeps_flip_and_jitter_after_the_crop():
    ops = _ops(_train_transform(hflip=True, jitter=0.2, augment={}))
    names = [t.__name__ for t in ops]
    assert names.index("RandomResizedCrop") < names.index("RandomHorizontalFlip") < names.index("ColorJitter") \
        < names.index("ToDtype") < names.index("ConditionAugment")
    ops = _ops(_train_transform(hflip=False, jitter=0.0, augment={}))
    assert v2.RandomHorizontalFlip not in ops and v2.ColorJitter not in ops and ConditionAugment in ops


def test_flip_happens_with_condition_augment():
    # left half dark, right half bright; a full-area crop of a square image is the whole image
    img = np.zeros((32, 32, 3), np.uint8)
    img[:, 16:] = 200
    tf = _train_transform(hflip=True, jitter=0.0, random_crop_scale=(1.0, 1.0), augment=IDENTITY)
    torch.manual_seed(0)
    left_brighter = [bool(out[:, :, :16].mean() > out[:, :, 16:].mean()) for out in (tf(img) for _ in range(16))]
    assert any(left_brighter) and not all(left_brighter)
