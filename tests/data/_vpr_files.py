"""Helpers for writing tiny image fixtures (imported by tests in tests/data)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def write_image(path: Path, seed: int, hw: tuple[int, int] = (12, 16)) -> Path:
    """Random colour image written with cv2 (format from the extension)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(seed).integers(0, 256, size=(*hw, 3), dtype=np.uint8)
    assert cv2.imwrite(str(path), img), path
    return path
