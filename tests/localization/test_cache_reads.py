"""The caches of src.localize are read: a second ModelVPR on the same checkpoint and database takes the
database descriptors from its cache, a second calibrate_model the fix std from its JSON, without calling
the expensive function again (these tests made it raise). "Same answer twice" alone also passed with a
cache that was written but never read."""
from __future__ import annotations

import math

import numpy as np
import pytest
from PIL import Image


class _Recomputed(RuntimeError):
    pass


def _refuse(*a, **kw):
    raise _Recomputed("the cached result was not used")


# ------------------------------------------------------------------------------ ModelVPR descriptor cache
# (the small_db_and_ckpt fixture: tests/localization/conftest.py)


def test_model_vpr_reads_the_descriptor_cache(small_db_and_ckpt, tmp_path, monkeypatch):
    import src.retrieval.evaluation as evaluation
    from src.localization.observer import ModelVPR

    db, ckpt = small_db_and_ckpt
    first = ModelVPR(ckpt, db, k=3, image_size=(48, 64), cache_dir=tmp_path)
    (f,) = tmp_path.glob("*.npy")
    np.testing.assert_array_equal(np.load(f), first.db_desc)
    monkeypatch.setattr(evaluation, "extract_descriptors", _refuse)
    with pytest.raises(_Recomputed):        # the patched function is the one ModelVPR computes with
        ModelVPR(ckpt, db, k=3, image_size=(48, 64), cache_dir=None)
    again = ModelVPR(ckpt, db, k=3, image_size=(48, 64), cache_dir=tmp_path)   # from the cache: no call
    np.testing.assert_array_equal(again.db_desc, first.db_desc)
    frames = [np.array(Image.open(p).convert("RGB")) for p in db.paths[:2]]
    np.testing.assert_array_equal(again.search(again.describe(frames)), first.search(first.describe(frames)))


# ------------------------------------------------------------------------------ calibrate_model fix_std cache
@pytest.mark.parametrize("offsets, expected", [
    (np.array([[[3.0, 4.0]]] * 12 + [[[90.0, 0.0]]] * 3), (math.sqrt(25.0 / 2), 12, 15)),
    (np.array([[[90.0, 0.0]]] * 4), (float("nan"), 0, 4)),          # none right: NaN, null in the JSON
])
def test_calibrate_model_reads_the_fix_std_cache(tmp_path, monkeypatch, offsets, expected):
    import src.localization.measured as measured
    import src.localization.observer as observer
    from src.localization.fix_noise import calibrate_model

    img = tmp_path / "db.png"
    img.write_bytes(b"x")
    monkeypatch.setattr(observer, "load_database",
                        lambda root, split="test": observer.Database([str(img)], np.zeros((1, 2))))
    monkeypatch.setattr(measured, "measure_retrievals", lambda *a, **kw: measured.MeasuredRetrievals(offsets, model="m"))
    ckpt = tmp_path / "m.ckpt"
    ckpt.write_bytes(b"ckpt")
    cache = tmp_path / "cache"
    first = calibrate_model(ckpt, tmp_path, cache_dir=cache)
    np.testing.assert_equal(first, expected)
    assert len(list(cache.glob("fix_std_*.json"))) == 1
    monkeypatch.setattr(measured, "measure_retrievals", _refuse)
    with pytest.raises(_Recomputed):        # another radius is another cache entry: measured again
        calibrate_model(ckpt, tmp_path, cache_dir=cache, radius=30.0)
    again = calibrate_model(ckpt, tmp_path, cache_dir=cache)          # from the cache: no call
    np.testing.assert_equal(again, expected)
    assert isinstance(again[0], float) and isinstance(again[1], int) and isinstance(again[2], int)
