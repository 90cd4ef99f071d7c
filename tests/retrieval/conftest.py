"""Fixtures for retrieval tests: a tiny image source whose colours encode the place, and a model
whose descriptor is the mean colour (so retrieval by colour is exact and hand-checkable)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from src.data.sources import PlaceSource

# 4 places 100 m apart; one distinct colour (BGR for cv2) each
PLACE_XY = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 100.0], [100.0, 100.0]])
PLACE_BGR = np.array([[0, 0, 255], [0, 255, 0], [255, 0, 0], [0, 255, 255]], dtype=np.uint8)


class MeanColour(torch.nn.Module):
    """Descriptor = L2-normalised mean colour of the image (3-D)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = x.mean((2, 3)) + 3.0  # shift: ImageNet-normalised values can be negative
        return torch.nn.functional.normalize(d, dim=1)


def _img(path: Path, bgr: np.ndarray, hw=(12, 16), noise: int = 0, seed: int = 0) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.empty((*hw, 3), np.int16)
    img[:] = bgr
    if noise:
        img += np.random.default_rng(seed).integers(-noise, noise + 1, img.shape, dtype=np.int16)
    assert cv2.imwrite(str(path), np.clip(img, 0, 255).astype(np.uint8))
    return str(path)


@pytest.fixture
def colour_source(tmp_path: Path) -> PlaceSource:
    """3 db images per place (few metres apart), 2 queries per place within 25 m; query 7 is at
    place 3's colour but 60 m away from it (its colour match is wrong)."""
    db_paths, utm_db, q_paths, utm_q = [], [], [], []
    for p, (xy, bgr) in enumerate(zip(PLACE_XY, PLACE_BGR)):
        for j in range(3):
            db_paths.append(_img(tmp_path / "db" / f"{p}_{j}.png", bgr, noise=3, seed=10 * p + j))
            utm_db.append(xy + [2.0 * j, 0.0])
        for j in range(2):
            q_paths.append(_img(tmp_path / "q" / f"{p}_{j}.jpg", bgr, hw=(20, 14), noise=3, seed=100 + 10 * p + j))
            utm_q.append(xy + [0.0, 5.0 + 5 * j])
    utm_q[7] = PLACE_XY[3] + [0.0, 60.0]
    return PlaceSource("colours", db_paths, q_paths, np.array(utm_db), np.array(utm_q),
                       q_conditions=["day", "night"] * 4)


@pytest.fixture
def mean_colour_model() -> MeanColour:
    return MeanColour()
