"""Every config option composes; unknown options fail with Hydra's list of valid ones."""
from __future__ import annotations

import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from src.utils.runtime import missing_keys
from tests.conftest import CONF, REPO, compose_cfg


def _options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


GROUPS = ["backbone", "aggregator", "data", "task", "pretrain_stage", "trainer", "logger", "callbacks", "debug",
          "experiment"]


@pytest.mark.parametrize("group,option", [(g, o) for g in GROUPS for o in _options(g)])
def test_every_option_composes(group, option, tmp_path):
    overrides = [f"{group}={option}"]
    if group == "task" and option == "pretrain":
        overrides.append("data=synthetic")
    cfg = compose_cfg("train", overrides, tmp_path)
    # real datasets leave their root mandatory (???): give one so that everything resolves
    for key in missing_keys(cfg):
        OmegaConf.update(cfg, key, str(tmp_path / "dataset"))
    container = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    assert container["task"]["name"] in ("finetune", "pretrain")
    assert "_target_" in container["backbone"] and "_target_" in container["trainer"]


@pytest.mark.parametrize("name", ["eval", "demo"])
def test_other_root_configs_compose(name, tmp_path):
    overrides = ["ckpt_path=x.ckpt"] if name == "eval" else []
    cfg = compose_cfg(name, overrides, tmp_path)
    OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)


@pytest.mark.parametrize("name", ["complexity", "export", "bench", "synthetic", "crossval"])
def test_tool_configs_compose(name):
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name=name, overrides=["ckpt_path=x.ckpt"] if name == "export" else [])
    GlobalHydra.instance().clear()
    assert OmegaConf.to_container(cfg, resolve=True)


def test_bench_speed_presets():
    from src.models.speed import MODEL_NAMES

    full, quick = (OmegaConf.to_container(OmegaConf.load(CONF / "speed" / f"{n}.yaml")) for n in ("full", "quick"))
    assert set(full["models"]) == set(MODEL_NAMES)
    assert quick["sizes"] == [[224, 224]] and quick["batches"] == [1] and quick["dtypes"] == ["fp32"]


def test_groups_mirror_code_modules():
    # each backbone option names a buildable backbone; each data option has loaders with _target_
    for opt in _options("backbone"):
        cfg = OmegaConf.load(CONF / "backbone" / f"{opt}.yaml")
        assert cfg.name == opt and cfg._target_.startswith(f"src.models.backbones.{opt}.")
    for opt in _options("data"):
        cfg = OmegaConf.load(CONF / "data" / f"{opt}.yaml")
        for split in (cfg.get("splits") or {}).values():
            assert split._target_.startswith("src.data.sources.")


def test_unknown_option_lists_valid_options():
    proc = subprocess.run([sys.executable, "-m", "src.train", "backbone=foo"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    err = proc.stderr
    assert "Could not find 'backbone/foo'" in err
    for opt in ("msgc", "vgg16", "alexnet", "mobilenetv3", "ghostnet"):
        assert opt in err


def test_missing_dataset_root_is_one_clear_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "src.train", "data=pitts30k", f"paths.root_dir={tmp_path}",
                           "logger=csv"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") and "data.root" in last


def test_the_demo_city_is_the_default_and_other_settings_get_their_own_folder(tmp_path):
    """make demo, src.evaluate and src.localize default to one city (the `demo` preset), so the README's
    commands run on the city the demo trained for; other settings get their own folder, so no run
    re-renders another's city; the paper sweep keeps the `small` preset under its own root."""
    demo = compose_cfg("train", ["experiment=demo"], tmp_path)
    plain = compose_cfg("eval", [], tmp_path)
    walk = compose_cfg("localize", [], tmp_path)
    probe = compose_cfg("train", ["experiment=demo", "+data.overrides.queries_train=800"], tmp_path)
    paper = compose_cfg("train", ["experiment=paper_synthetic"], tmp_path)
    data = f"{tmp_path}/data/synthetic"
    assert demo.data.root == plain.data.root == walk.data.root == f"{data}/demo_seed0"
    assert demo.data.splits.test.mat_path == f"{data}/demo_seed0/datasets/synthetic_test.mat"
    assert probe.data.root.startswith(f"{data}/demo_seed0_") and len(probe.data.root) == len(f"{data}/demo_seed0_") + 8
    assert paper.data.root == f"{data}/paper_small_seed0" and paper.data.preset == "small"
    assert "data/synthetic/demo_seed0" in (REPO / "README.md").read_text()
