"""city_dir names a folder after the city the overrides make, not after how they are spelt."""
from __future__ import annotations

from omegaconf import OmegaConf

from src.data.synthetic.naming import city_dir


def test_the_same_city_gets_the_same_folder():
    assert city_dir("d", "demo", 0, {"queries_train": 800}) == city_dir("d", "demo", 0, {"queries_train": 800.0})
    assert city_dir("d", "demo", 0, {"queries_train": 800}) == "d/demo_seed0_11e460c2"  # as before this fix
    cfg = OmegaConf.create({"queries_train": 800.0})
    assert city_dir("d", "demo", 0, cfg) == "d/demo_seed0_11e460c2"


def test_overrides_equal_to_the_preset_are_the_default_city():
    assert city_dir("data/synthetic", "demo", 0, {}) == "data/synthetic/demo_seed0"
    assert city_dir("data/synthetic", "demo", 0, None) == "data/synthetic/demo_seed0"
    assert city_dir("data/synthetic", "demo", 0, {"query_lateral_max": 2.5}) == "data/synthetic/demo_seed0"
    assert city_dir("d", "demo", 0, {"train_condition_mix": None, "queries_test": 1000.0}) == "d/demo_seed0"
    # the paper sweep's prefixed name: the preset is the one it ends with
    assert city_dir("data/synthetic", "paper_small", 0, {}) == "data/synthetic/paper_small_seed0"
    assert city_dir("d", "paper_small", 0, {"queries_test": 200}) == "d/paper_small_seed0"
    assert city_dir("d", "paper_small", 0, {"queries_test": 201}).startswith("d/paper_small_seed0_")


def test_different_settings_get_different_folders():
    names = {city_dir("d", "demo", 0, ov) for ov in
             ({}, {"queries_train": 801}, {"queries_train": 802}, {"query_lateral_max": 2.0},
              {"condition_mix": {"day": 1.0}})}
    assert len(names) == 5
    assert city_dir("d", "demo", 1, {}) == "d/demo_seed1"


def test_overrides_the_city_rejects_still_get_their_own_folder():
    a = city_dir("d", "demo", 0, {"no_such_knob": 1})
    assert a.startswith("d/demo_seed0_") and a != city_dir("d", "demo", 0, {"no_such_knob": 2})
