"""augment_target=queries: only the training queries of a triplet are augmented."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from src.data.datamodules import VPRDataModule
from src.data.sources import PlaceSource

# a strong, always-on exposure change: every augmented image differs from its plain version
_AUG = {"crop_scale": None, "p_night": 1.0, "p_sunset": 0.0, "night_exposure": [0.05, 0.05],
        "exposure_std": 0.0, "wb_std": 0.0, "gamma": [1.0, 1.0], "blur_prob": 0.0, "noise_max": 0.0,
        "night_noise_max": 0.0, "occluder_prob": 0.0}


def _images(folder, name: str, n: int) -> list[str]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        p = folder / f"{name}_{i:03d}.png"
        Image.fromarray(np.full((8, 8, 3), 180, np.uint8)).save(p)
        paths.append(str(p))
    return paths


def _dm(tmp_path, **kw) -> VPRDataModule:
    db, q = _images(tmp_path / "db", "db", 3), _images(tmp_path / "q", "q", 3)
    src = PlaceSource("toy_train", db, q, np.zeros((3, 2)), np.zeros((3, 2)))
    return VPRDataModule({"train": src}, image_size=(8, 8), **kw)


def _brightness(dm: VPRDataModule, paths: list[str], train: bool) -> list[float]:
    ds = dm.image_dataset(paths, train=train)
    return [float(ds[i][0].mean()) for i in range(len(paths))]


def test_only_queries_are_augmented(tmp_path):
    dm = _dm(tmp_path, augment=_AUG, augment_target="queries")
    src = dm.source("train")
    plain = _brightness(dm, src.db_paths + src.q_paths, train=False)
    seen = _brightness(dm, src.db_paths + src.q_paths, train=True)
    n = len(src.db_paths)
    assert np.allclose(seen[:n], plain[:n], atol=1e-5)            # database as captured
    assert all(s < p - 0.5 for s, p in zip(seen[n:], plain[n:]))    # queries darkened ("night")


def test_default_target_augments_every_triplet_image(tmp_path):
    dm = _dm(tmp_path, augment=_AUG)
    src = dm.source("train")
    plain = _brightness(dm, src.db_paths + src.q_paths, train=False)
    seen = _brightness(dm, src.db_paths + src.q_paths, train=True)
    assert all(s < p - 0.5 for s, p in zip(seen, plain))


def test_bad_target_names_the_key(tmp_path):
    with pytest.raises(ValueError, match="augment_target"):
        _dm(tmp_path, augment=_AUG, augment_target="database")
