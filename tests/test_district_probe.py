"""benchmarks/district_probe.py: the training district's content and whether a variant keeps val/test."""
from __future__ import annotations

from benchmarks.district_probe import describe, same_district

TINY = {"queries_train": 20}  # the tiny preset's own figures; no demo overrides


def test_counts_are_those_of_the_generated_plan():
    info, city, plans = describe({}, "tiny", base=TINY)
    for split in ("train", "val", "test"):
        row = info[split]
        assert row["db_images"] == row["db_places"] * int(city.cfg["db_yaws"]) == len(plans[split]["db"])
        assert row["queries"] == int(city.cfg[f"queries_{split}"])
        assert 0 < row["places_with_a_query_within_10m"] <= row["places_with_a_query_within_25m"] <= row["db_places"]
    assert info["scenes"]["train_views"] == info["scenes"]["classes"] * int(city.cfg["places_train_per_class"])


def test_a_wider_training_district_changes_the_val_and_test_districts():
    base = describe({}, "tiny", base=TINY)
    assert same_district(base, describe({}, "tiny", base=TINY), "val")          # deterministic
    assert same_district(base, describe({"queries_train": 40}, "tiny", base=TINY), "val")  # queries only
    wide = describe({"train_cols": 3}, "tiny", base=TINY)
    assert wide[0]["train"]["db_places"] > base[0]["train"]["db_places"]
    assert not same_district(base, wide, "val") and not same_district(base, wide, "test")
