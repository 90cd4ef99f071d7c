"""Fixtures shared by the localisation tests."""
import numpy as np
import pytest
from PIL import Image


@pytest.fixture(scope="module")
def small_db_and_ckpt(tmp_path_factory):
    """A six-image database (random 48x64 images at positions 0..11) and a tiny checkpoint over it."""
    from src.localization.observer import Database
    from tests._own_data import write_tiny_checkpoint

    d = tmp_path_factory.mktemp("db")
    rng = np.random.default_rng(0)
    paths = []
    for i in range(6):
        p = d / f"img{i}.png"
        Image.fromarray(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)).save(p)
        paths.append(str(p))
    db = Database(paths, np.arange(12, dtype=np.float64).reshape(6, 2))
    return db, write_tiny_checkpoint(d / "tiny.ckpt", paths)
