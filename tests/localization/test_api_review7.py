"""Review 7 (api): ModelVPR takes RGB uint8 frames only (an RGBA frame was a raw torch error, a float 0..255
frame a wrong descriptor); walk.seed is an integer >= 0, checked before any work."""
from __future__ import annotations

import numpy as np
import pytest

from src.utils.errors import DataError
from tests.conftest import compose_cfg


@pytest.fixture(scope="module")
def vpr(small_db_and_ckpt):
    """ModelVPR over the shared six-image database and tiny checkpoint (tests/localization/conftest.py)."""
    from src.localization.observer import ModelVPR

    db, ckpt = small_db_and_ckpt
    return ModelVPR(ckpt, db, k=3, image_size=(48, 64), cache_dir=None)


def _frame():
    return np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)


@pytest.mark.parametrize("make, what", [
    (lambda f: np.dstack([f, np.full(f.shape[:2], 255, np.uint8)]), r"uint8 array of shape \(48, 64, 4\)"),
    (lambda f: f.astype(np.float32), r"float32 array of shape \(48, 64, 3\)"),
    (lambda f: f.astype(np.float32) / 255, "float32"),
    (lambda f: f.mean(2).astype(np.uint8), r"shape \(48, 64\)"),
    (lambda f: f[:0], r"shape \(0, 64, 3\)")])
def test_model_vpr_refuses_a_frame_that_is_not_rgb_uint8(vpr, make, what):
    with pytest.raises(ValueError, match=rf"^ModelVPR: frame 1 must be an RGB uint8 image \(H, W, 3\), got a .*{what}"):
        vpr.describe([_frame(), make(_frame())])


def test_model_vpr_frames_through_the_streaming_localizer(vpr):
    from src.fusion.kalman import paper_config
    from src.fusion.streaming import StreamingLocalizer

    loc = StreamingLocalizer(None, paper_config(), 100.0, start_xy=(0, 0), observer=vpr)
    with pytest.raises(ValueError, match="ModelVPR: frame 0 must be an RGB uint8 image"):
        loc.push_image(1.0, _frame().astype(np.float32))
    cands = loc.push_image(1.0, _frame())
    assert cands.shape == (3, 2)
    d = vpr.describe([_frame()])
    assert d.shape == (1, vpr.db_desc.shape[1]) and np.isfinite(d).all()


@pytest.mark.parametrize("seed", ["-1", "-4294967296"])
def test_walk_seed_is_bounded_before_the_city_loads(tmp_path, seed):
    """walk.seed=-1 passed the check and crashed in the walk simulation with a traceback, leaving a run folder."""
    from src.localization.cli import run_walks

    missing = tmp_path / "no_city_here"
    cfg = compose_cfg("localize", ["walk=short", f"data.root={missing}", "vpr=oracle", "walks=1",
                                   f"walk.seed={seed}"], tmp_path)
    with pytest.raises(DataError, match=rf"^walk\.seed={seed}: expected an integer >= 0"):
        run_walks(cfg)
    assert not missing.exists()
