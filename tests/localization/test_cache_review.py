"""Caches and inputs of src.localize that were used silently or crashed with a raw traceback: a corrupt
descriptor cache (ModelVPR), a corrupt fix_std cache (calibrate_model), a city of other settings or an
older generator at data.root (ensure_city), saved measured lists shorter than sim.k (run_measured)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from src.utils.errors import DataError
from tests.conftest import compose_cfg


# ------------------------------------------------------------------------------ ModelVPR descriptor cache
# (the small_db_and_ckpt fixture: tests/localization/conftest.py)


@pytest.mark.parametrize("corrupt", ["truncate", "garbage", "rows", "pickled", "ints"])
def test_corrupt_descriptor_cache_is_recomputed_and_rewritten(small_db_and_ckpt, tmp_path, corrupt):
    """A truncated / garbage cached .npy crashed ModelVPR with numpy's ValueError; one with other rows was
    used as it was (searches over the wrong database). Now: recomputed, and the cache rewritten."""
    from src.localization.observer import ModelVPR

    db, ckpt = small_db_and_ckpt
    ref = ModelVPR(ckpt, db, k=3, image_size=(48, 64), cache_dir=tmp_path)
    (f,) = tmp_path.glob("*.npy")
    data = f.read_bytes()
    if corrupt == "truncate":
        f.write_bytes(data[: len(data) // 2])
    elif corrupt == "garbage":
        f.write_bytes(b"not a numpy file at all")
    elif corrupt == "rows":
        np.save(f, ref.db_desc[:2])
    elif corrupt == "pickled":
        np.save(f, np.array([{"a": 1}] * 6, dtype=object), allow_pickle=True)
    else:
        np.save(f, np.zeros(ref.db_desc.shape, np.int64))
    again = ModelVPR(ckpt, db, k=3, image_size=(48, 64), cache_dir=tmp_path)
    np.testing.assert_allclose(again.db_desc, ref.db_desc, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.load(f, allow_pickle=False), ref.db_desc, rtol=1e-5, atol=1e-6)  # rewritten
    assert [p.name for p in tmp_path.iterdir()] == [f.name]                     # no temporary left behind


# ------------------------------------------------------------------------------ fix_std cache
@pytest.mark.parametrize("content", ['{"fix_std": 6.3, "ri', "", '{"fix_std": 6.3}', "[1, 2]",
                                     '{"fix_std": "x", "right": 1, "queries": 2}', "\xff\xfe"])
def test_corrupt_fix_std_cache_is_recomputed(tmp_path, monkeypatch, content):
    """A truncated, empty or foreign JSON at the fix_std cache path crashed fix_std=auto (JSONDecodeError,
    KeyError); now it is recomputed and overwritten."""
    import src.localization.measured as measured
    import src.localization.observer as observer
    from src.localization.fix_noise import calibrate_model

    img = tmp_path / "db.png"
    img.write_bytes(b"x")
    monkeypatch.setattr(observer, "load_database", lambda root, split="test": observer.Database([str(img)],
                                                                                                  np.zeros((1, 2))))
    calls = []
    offsets = np.array([[[3.0, 4.0]]] * 12 + [[[90.0, 0.0]]] * 3)

    def fake_measure(*a, **kw):
        calls.append(1)
        return measured.MeasuredRetrievals(offsets, model="m")

    monkeypatch.setattr(measured, "measure_retrievals", fake_measure)
    ckpt = tmp_path / "m.ckpt"
    ckpt.write_bytes(b"ckpt")
    cache = tmp_path / "cache"
    first = calibrate_model(ckpt, tmp_path, cache_dir=cache)
    assert first[1:] == (12, 15) and first[0] == pytest.approx(np.sqrt(25.0 / 2)) and len(calls) == 1
    assert calibrate_model(ckpt, tmp_path, cache_dir=cache) == first and len(calls) == 1   # a good cache is reused
    (f,) = cache.glob("fix_std_*.json")
    f.write_bytes(content.encode("latin-1"))
    assert calibrate_model(ckpt, tmp_path, cache_dir=cache) == first and len(calls) == 2
    assert json.loads(f.read_text())["right"] == 12                                  # overwritten


# ------------------------------------------------------------------------------ ensure_city
def _fake_city(root: Path, preset="tiny", seed=0, overrides=None, stale=False) -> Path:
    """A 'complete' city for prepare(): the files it checks and a manifest of these settings."""
    from src.data.synthetic.dataset import SPLITS, config_hash, make_config

    cfg = make_config(preset, seed, dict(overrides or {}))
    for s in SPLITS:
        (root / "datasets").mkdir(parents=True, exist_ok=True)
        (root / "datasets" / f"synthetic_{s}.mat").write_bytes(b"")
    (root / "places365").mkdir(exist_ok=True)
    (root / "places365" / "categories_places365.txt").write_text("")
    (root / "manifest.json").write_text(json.dumps({"config": cfg, "hash": "0" * 64 if stale else config_hash(cfg)}))
    return root


def _data(root, **over):
    from omegaconf import OmegaConf

    return OmegaConf.create({"root": str(root), "preset": "tiny", "seed": 0, "overrides": {}, **over})


def test_ensure_city_goes_through_prepare(tmp_path, monkeypatch):
    """ensure_city (src.localize, candidates=measured) called prepare only when data.root had no manifest:
    a city of an older generator or of other settings than data.overrides was used silently."""
    import src.data.synthetic.dataset as ds
    from src.localization.cli import ensure_city

    generated = []

    def fake_generate(cfg, tmp, **kw):
        generated.append(cfg)
        raise RuntimeError("generate")

    monkeypatch.setattr(ds, "generate", fake_generate)
    same = _fake_city(tmp_path / "same")
    assert ensure_city(_data(same)) == same and not generated                   # same settings: a no-op
    with pytest.raises(DataError, match=r"manifest\.json: holds a synthetic city generated with other settings "
                                        r"\(differing: queries_test\); .*data\.overrides") as ei:
        ensure_city(_data(same, overrides={"queries_test": 50}))
    assert "\n" not in str(ei.value) and not generated
    with pytest.raises(DataError, match=r"^data: unknown synthetic-city option 'bogus'"):
        ensure_city(_data(same, overrides={"bogus": 1}))
    stale = _fake_city(tmp_path / "stale", stale=True)                           # same settings, older generator
    with pytest.raises(RuntimeError, match="generate"):
        ensure_city(_data(stale))
    assert len(generated) == 1


# ------------------------------------------------------------------------------ measured lists shorter than sim.k
def test_saved_measured_lists_shorter_than_sim_k_are_refused(tmp_path):
    """measured_retrievals= saved with K=5 silently capped sim.k=25 lists at 5."""
    from src.localization.measured import MeasuredCandidates, MeasuredRetrievals, run_measured
    from src.localization.semireal import SimConfig

    npz = tmp_path / "m5.npz"
    MeasuredRetrievals(np.random.default_rng(0).normal(0, 30, (20, 5, 2)), model="m").save(npz)
    m = MeasuredRetrievals.load(npz)
    gt = np.column_stack([np.arange(20.0), np.zeros((20, 2))])
    msg = rf"^{npz}: measured_retrievals hold top-5 lists, fewer than sim\.k=25; .*sim\.k=5$"
    with pytest.raises(DataError, match=msg):
        MeasuredCandidates(m)(gt, SimConfig(k=25), 0)
    obs, _ = MeasuredCandidates(m)(gt, SimConfig(k=5), 0)                         # K >= sim.k: as before
    assert {len(o.candidates) for o in obs} == {5}
    fresh = MeasuredRetrievals(m.offsets, model="m")                              # measured in this run: no file
    assert {len(o.candidates) for o in MeasuredCandidates(fresh)(gt, SimConfig(k=25), 0)[0]} == {5}
    rec = tmp_path / "rec.txt"
    rec.write_text("not read: the lists are checked first\n")
    cfg = compose_cfg("localize", [f"recording={rec}", "candidates=measured", f"measured_retrievals={npz}",
                                   "seeds=1", f"output={tmp_path / 'out'}"], tmp_path)
    with pytest.raises(DataError, match=msg) as ei:
        run_measured(cfg)
    assert "\n" not in str(ei.value)
