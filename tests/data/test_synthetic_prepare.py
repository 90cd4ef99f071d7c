"""prepare(): deterministic output, manifest cache (no-op / regeneration), atomic replacement."""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from src.data.dbstruct import load_dbstruct
from src.data.synthetic import config_hash, make_config, prepare, preset_config, read_manifest
from src.data.synthetic import dataset as ds
from src.utils.errors import DataError

# a smaller tiny: fewer cutouts and scene images, so each generation takes ~1 s
SMALLER = {"db_yaws": 3, "image_width": 48, "image_height": 36, "places_train_per_class": 1,
           "places_val_per_class": 1, "queries_train": 8, "queries_val": 6, "queries_test": 6}


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "manifest.json"}


def test_same_seed_gives_byte_identical_dataset_any_worker_count(tmp_path):
    a = prepare(tmp_path / "a", preset="tiny", seed=0, overrides=SMALLER, workers=2, progress=False)
    b = prepare(tmp_path / "b", preset="tiny", seed=0, overrides=SMALLER, workers=1, progress=False)
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys()
    assert any(k.endswith(".mat") for k in fa) and sum(k.endswith(".jpg") for k in fa) > 100  # ~190 images
    diff = [k for k in fa if fa[k] != fb[k]]
    assert diff == []
    assert read_manifest(a)["hash"] == read_manifest(b)["hash"]
    c = prepare(tmp_path / "c", preset="tiny", seed=1, overrides=SMALLER, progress=False)
    fc = _files(c)
    assert fc["datasets/synthetic_test.mat"] != fa["datasets/synthetic_test.mat"]
    common = [k for k in fa if k.endswith(".jpg") and k in fc]
    assert sum(fa[k] != fc[k] for k in common) > 0.9 * len(common)


def test_manifest_cache_noop_and_regeneration(tmp_path):
    root = tmp_path / "syn"
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    m1 = read_manifest(root)
    mtime = (root / "manifest.json").stat().st_mtime_ns
    t0 = time.perf_counter()
    assert prepare(root, preset="tiny", seed=0, overrides=dict(SMALLER), progress=False) == root
    assert time.perf_counter() - t0 < 0.5
    assert (root / "manifest.json").stat().st_mtime_ns == mtime       # nothing rewritten
    # a changed knob at a folder the user named is refused (nothing rewritten) ...
    with pytest.raises(DataError, match=r"syn/manifest.json: holds a synthetic city generated with other settings "
                                        r"\(differing: queries_test\)"):
        prepare(root, preset="tiny", seed=0, overrides={**SMALLER, "queries_test": 3}, progress=False)
    assert (root / "manifest.json").stat().st_mtime_ns == mtime
    # ... and replaced with force (here: fewer test queries)
    prepare(root, preset="tiny", seed=0, overrides={**SMALLER, "queries_test": 3}, progress=False, force=True)
    m2 = read_manifest(root)
    assert m2["hash"] != m1["hash"]
    assert load_dbstruct(root / "datasets" / "synthetic_test.mat").num_queries == 3
    assert m2["config"]["queries_test"] == 3
    leftovers = [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name or ".old-" in p.name]
    assert leftovers == []
    # kwargs overrides are equivalent to the overrides mapping (still a no-op)
    mtime2 = (root / "manifest.json").stat().st_mtime_ns
    assert prepare(root, preset="tiny", seed=0, progress=False, **{**SMALLER, "queries_test": 3}) == root
    assert (root / "manifest.json").stat().st_mtime_ns == mtime2


def test_failed_generation_keeps_the_old_dataset(tmp_path, monkeypatch):
    root = tmp_path / "syn"
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    before = read_manifest(root)["hash"]

    def boom(*a, **k):
        raise RuntimeError("render crashed")

    monkeypatch.setattr(ds, "_run_tasks", boom)
    with pytest.raises(RuntimeError, match="render crashed"):
        prepare(root, preset="tiny", seed=0, overrides={**SMALLER, "queries_val": 2}, progress=False, force=True)
    assert read_manifest(root)["hash"] == before
    assert load_dbstruct(root / "datasets" / "synthetic_val.mat").num_queries == SMALLER["queries_val"]
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_refuses_to_overwrite_a_foreign_folder(tmp_path):
    root = tmp_path / "mine"
    root.mkdir()
    (root / "thesis.txt").write_text("precious")
    with pytest.raises(DataError, match="refusing"):
        prepare(root, preset="tiny", overrides=SMALLER, progress=False)
    assert (root / "thesis.txt").read_text() == "precious"


def test_config_validation_and_hash():
    with pytest.raises(ValueError, match="unknown synthetic-city option 'no_such_knob'"):
        make_config("tiny", 0, {"no_such_knob": 1})
    with pytest.raises(ValueError, match="unknown synthetic preset"):
        preset_config("huge")
    with pytest.raises(ValueError, match="query_offset_min"):
        make_config("tiny", 0, {"query_offset_min": 5.0, "query_offset_max": 4.0})
    a = make_config("tiny", 0, {})
    assert config_hash(a) == config_hash(make_config("tiny", 0, {}))
    assert config_hash(a) != config_hash(make_config("tiny", 1, {}))
    assert config_hash(a) != config_hash(make_config("tiny", 0, {"occluder_rate": 0.5}))
    # values are coerced to the preset's types (CLI / Hydra strings)
    b = make_config("tiny", 0, {"db_spacing": "20", "lakeside": "true"})
    assert config_hash(a) == config_hash(b)
    for name in ("tiny", "small"):
        cfg = preset_config(name)
        for knob in ("db_spacing", "query_offset_min", "query_offset_max", "db_yaw_jitter_deg", "condition_mix",
                     "occluder_rate", "noise", "n_styles", "repeat_frac", "park_frac"):
            assert knob in cfg


def test_cli_generates_and_prints_summary(tmp_path, capsys):
    from tests.reliability._cli import run_cli

    args = [f"root={tmp_path / 'cli'}", "preset=tiny", "progress=false"] + [f"{k}={v}" for k, v in SMALLER.items()]
    code, _ = run_cli("src.data.synthetic", args, tmp_path, capsys)
    assert code == 0
    assert read_manifest(tmp_path / "cli")["config"]["db_yaws"] == SMALLER["db_yaws"]
    code, err = run_cli("src.data.synthetic", [f"root={tmp_path / 'cli'}", "preset=tiny", "+bogus_knob=3"], tmp_path,
                        capsys)
    assert code == 2 and "error: unknown synthetic-city option 'bogus_knob'" in err
    assert np.isfinite(read_manifest(tmp_path / "cli")["generation_seconds"])
    # another seed or preset at that root is refused, not silently served (nor summarised as asked)
    for other in ("seed=1", "preset=small"):
        code, err = run_cli("src.data.synthetic", [f"root={tmp_path / 'cli'}", "preset=tiny", other, "progress=false"],
                            tmp_path, capsys)
        assert code == 2 and "holds the synthetic city 'tiny' seed 0" in err, err
    assert read_manifest(tmp_path / "cli")["config"]["db_yaws"] == SMALLER["db_yaws"]   # left as it was


def test_cli_config_lists_exactly_the_presets_knobs():
    from omegaconf import OmegaConf

    from src.data.synthetic.job import RUNNER_KEYS

    conf = OmegaConf.load(Path(__file__).resolve().parents[2] / "conf" / "synthetic.yaml")
    knobs = {k: v for k, v in conf.items() if k not in (*RUNNER_KEYS, "defaults", "hydra")}
    for preset in ("tiny", "small", "demo"):
        assert set(knobs) == set(preset_config(preset))
    assert all(v is None for v in knobs.values())  # null: the preset's value, never a second default

def test_a_city_asked_for_by_folder_alone_is_used_as_generated(tmp_path, capsys):
    """No settings asked for (e.g. ``src.evaluate data.root=<the demo's city>``): the city there is read as
    it is, with one line naming the knobs that differ, and nothing is rewritten."""
    root = tmp_path / "my_city"
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    mtime = (root / "manifest.json").stat().st_mtime_ns
    assert prepare(root, preset="small", seed=0, progress=False) == root
    err = capsys.readouterr().err
    assert f"[data] {root}: using the synthetic city there as it was generated (preset tiny, seed 0;" in err
    assert (root / "manifest.json").stat().st_mtime_ns == mtime
    assert read_manifest(root)["config"]["queries_test"] == SMALLER["queries_test"]


def test_a_folder_named_after_its_settings_is_regenerated_when_the_preset_changes(tmp_path, monkeypatch):
    """The configs' default root (``<preset>_seed<seed>[_<hash of overrides>]``) belongs to the framework:
    when the preset behind it changes, the city is regenerated there (as it always was)."""
    from src.data.synthetic.naming import city_dir

    root = Path(city_dir(str(tmp_path), "tiny", 0, SMALLER))
    assert root.name.startswith("tiny_seed0_") and len(root.name) == len("tiny_seed0_") + 8
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    before = read_manifest(root)
    m = dict(before)
    m["config"] = {**before["config"], "db_spacing": before["config"]["db_spacing"] + 1.0}
    m["hash"] = "0" * 64
    (root / "manifest.json").write_text(json.dumps(m))
    prepare(root, preset="tiny", seed=0, overrides=SMALLER, progress=False)
    assert read_manifest(root)["hash"] == before["hash"]


def test_default_city_roots_are_named_after_their_overrides():
    from omegaconf import OmegaConf

    from src.data.synthetic.naming import city_dir

    assert city_dir("data/synthetic", "small", 0, {}) == "data/synthetic/small_seed0"
    a = city_dir("d", "small", 0, {"queries_test": 1000, "condition_mix": {"day": 0.7, "night": 0.3}})
    b = city_dir("d", "small", 0, OmegaConf.create({"condition_mix": {"night": 0.3, "day": 0.7}, "queries_test": 1000}))
    assert a == b != city_dir("d", "small", 0, {"queries_test": 999}) and a.startswith("d/small_seed0_")
