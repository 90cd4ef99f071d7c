"""Training-query conditions of the synthetic city (``train_condition_mix``)."""
from __future__ import annotations

from collections import Counter

import pytest

from src.data.synthetic import SyntheticCity, config_hash, make_config
from src.data.synthetic.dataset import plan_split


def _plan(**overrides):
    cfg = make_config("tiny", seed=0, overrides={"queries_train": 30, "queries_val": 12, **overrides})
    city = SyntheticCity(cfg)
    return cfg, {s: plan_split(city, s)["queries"] for s in ("train", "val")}


def test_train_condition_mix_sets_the_training_queries_only():
    mix = {"day": 0.7, "sunset": 0.15, "night": 0.15}
    _, base = _plan(condition_mix=mix)
    _, bal = _plan(condition_mix=mix, train_condition_mix={"day": 1, "sunset": 1, "night": 1})
    assert Counter(q["condition"] for q in bal["train"]) == {"day": 10, "sunset": 10, "night": 10}
    assert Counter(q["condition"] for q in base["train"]) == {"day": 21, "sunset": 5, "night": 4} or \
        Counter(q["condition"] for q in base["train"]) == {"day": 21, "sunset": 4, "night": 5}
    # positions and the other splits are untouched
    assert [(q["x"], q["y"]) for q in bal["train"]] == [(q["x"], q["y"]) for q in base["train"]]
    assert bal["val"] == base["val"]


def test_unset_train_condition_mix_keeps_existing_caches_valid():
    cfg = make_config("tiny", seed=0)
    assert cfg["train_condition_mix"] is None
    legacy = {k: v for k, v in cfg.items() if k != "train_condition_mix"}
    assert config_hash(cfg) == config_hash(legacy)
    other = make_config("tiny", seed=0, overrides={"train_condition_mix": {"night": 1.0}})
    assert config_hash(other) != config_hash(cfg)


def test_bad_train_condition_mix_is_named():
    with pytest.raises(ValueError, match="train_condition_mix"):
        make_config("tiny", overrides={"train_condition_mix": {"dusk": 1.0}})
    with pytest.raises(ValueError, match="train_condition_mix"):
        make_config("tiny", overrides={"train_condition_mix": 0.5})
