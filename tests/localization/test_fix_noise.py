"""The fix std of the extended filters from the VPR source (fix_std: auto; src.localization.fix_noise)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from src.fusion.kalman import FusionConfig, default_config, paper_config
from src.localization.fix_noise import (MIN_RIGHT, apply_fix_std, calibrate_model, fix_std_from_offsets,
                                        resolve_fix_std)
from src.localization.semireal import SimConfig
from src.utils.errors import DataError
from tests.conftest import compose_cfg
from tests.localization.test_localize import tiny_ckpt  # noqa: F401  (the module's checkpoint fixture)


def test_fix_std_is_the_per_axis_rms_of_the_right_rank1_offsets():
    off = np.array([[3.0, 4.0], [0.0, 1.0], [30.0, 0.0], [np.nan, 0.0]])   # 5 m, 1 m right; 30 m wrong; NaN skipped
    std, n = fix_std_from_offsets(off)
    assert n == 2 and std == pytest.approx(math.sqrt((25.0 + 1.0) / 2 / 2))
    lists = np.stack([off, off + 100.0], axis=1)                          # (Q, K, 2): rank 1 only
    assert fix_std_from_offsets(lists) == (std, n)
    assert fix_std_from_offsets(off, radius=0.5)[1] == 0 and math.isnan(fix_std_from_offsets(off, radius=0.5)[0])
    rng = np.random.default_rng(0)
    big = rng.normal(0.0, 4.0, (20000, 2))
    assert fix_std_from_offsets(big)[0] == pytest.approx(4.0, rel=0.02)  # Gaussian offsets: their std
    with pytest.raises(ValueError, match="offsets"):
        fix_std_from_offsets(np.zeros((3, 3)))


def test_resolve_each_source():
    sim = SimConfig(true_noise=1.3)
    assert resolve_fix_std("auto", "semireal", sim=sim)[0] == 1.3
    assert resolve_fix_std("auto", "simulated", vpr={"sim": {"true_noise": 0.7}})[0] == 0.7
    assert resolve_fix_std("auto", "oracle", vpr={"noise": 2.0})[0] == 2.0
    assert resolve_fix_std("auto", "recorded")[0] is None                 # no validation split: as composed
    assert resolve_fix_std(None, "model")[0] is None
    assert resolve_fix_std(4, "model")[0] == 4.0 and resolve_fix_std("4.5", "semireal")[0] == 4.5
    few = np.array([[1.0, 0.0]] * (MIN_RIGHT - 1) + [[90.0, 0.0]] * 50)
    assert resolve_fix_std("auto", "measured", offsets=few)[0] is None
    many = np.array([[2.0, 0.0]] * MIN_RIGHT)
    assert resolve_fix_std("auto", "measured", offsets=many)[0] == pytest.approx(math.sqrt(2.0))
    for bad in ("often", -1, 0, float("inf")):
        with pytest.raises(DataError, match="fix_std"):
            resolve_fix_std(bad, "semireal", sim=sim)
    with pytest.raises(DataError, match="ckpt_path"):
        resolve_fix_std("auto", "model")


def test_apply_sets_the_extended_filters_and_leaves_the_papers_kf():
    for cfg in (default_config(), FusionConfig(filter="ekf"), FusionConfig(filter="pf")):
        assert apply_fix_std(cfg, 6.0).obs_std == 6.0 and apply_fix_std(cfg, 6.0).filter == cfg.filter
        assert apply_fix_std(cfg, None) is cfg
    kf = paper_config()
    assert apply_fix_std(kf, 6.0) is kf


def test_model_calibration_on_the_validation_split_is_cached(tiny_city, tiny_ckpt, tmp_path):  # noqa: F811
    from src.localization.measured import measure_retrievals

    std, n, q = calibrate_model(tiny_ckpt, tiny_city, image_size=(48, 64), cache_dir=tmp_path)
    m = measure_retrievals(tiny_ckpt, tiny_city, k=1, image_size=(48, 64), split="val")
    assert q == len(m.offsets) > 0
    ref = fix_std_from_offsets(m.offsets)
    assert n == ref[1] and (std == pytest.approx(ref[0]) or (n == 0 and math.isnan(std)))
    assert len(list(tmp_path.glob("fix_std_*.json"))) == 1
    assert calibrate_model(tiny_ckpt, tiny_city, image_size=(48, 64), cache_dir=tmp_path)[1:] == (n, q)


def test_walk_mode_reports_the_fix_std_it_used(tiny_city, tiny_ckpt, tmp_path):  # noqa: F811
    from src.localize import localize

    base = ["walk=short", "walk.length_m=120", "walks=1", f"data.root={tiny_city}", "vpr=oracle", "vpr.noise=1.5"]
    rep = localize(compose_cfg("localize", base, tmp_path))
    assert rep["fix_std"] == 1.5 and "oracle" in rep["fix_std_note"]
    rep = localize(compose_cfg("localize", base + ["fix_std=null"], tmp_path / "b"))
    assert rep["fix_std"] == default_config().obs_std
    rep = localize(compose_cfg("localize", base[:-2] + [f"ckpt_path={tiny_ckpt}", "vpr.image_size=[48,64]"],
                               tmp_path / "c"))
    std, n, _ = calibrate_model(tiny_ckpt, tiny_city, image_size=(48, 64), cache_dir=tmp_path / "c" / "cache" / "localize_db")
    assert rep["fix_std"] == (std if n >= MIN_RIGHT else default_config().obs_std)
    assert "validation" in rep["fix_std_note"]
