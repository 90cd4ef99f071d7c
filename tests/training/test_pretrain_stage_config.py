"""The pretraining stage as composed config (conf/pretrain_stage/): no YAML read behind Hydra's back."""
from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from src.training.stages import has_pretrain_stage, pretrain_stage_cfg
from tests.conftest import compose_cfg


@pytest.mark.parametrize("option", ["none", "scenes", "places365"])
def test_every_option_composes(option, tmp_path):
    cfg = compose_cfg("train", [f"pretrain_stage={option}"], tmp_path)
    assert has_pretrain_stage(cfg) == (option != "none")
    assert cfg.task.name == "finetune"  # the run's own task is untouched


def test_scenes_stage_is_the_runs_config_with_the_pretrain_task(tmp_path):
    cfg = compose_cfg("train", ["experiment=demo", "pretrain_stage.trainer.max_epochs=3",
                                "pretrain_stage.task.image_size=[32,32]"], tmp_path)
    st = pretrain_stage_cfg(cfg)
    assert st.task.name == "pretrain" and list(st.task.image_size) == [32, 32]
    assert st.task.datamodule.image_size == [32, 32]                  # relative interpolation, in the stage
    assert st.trainer.max_epochs == 3 and cfg.trainer.max_epochs == 2  # merged onto the run's trainer
    assert st.task.module.scheduler.T_max == 3                         # ${trainer.max_epochs}: the stage's
    assert st.data.name == cfg.data.name and st.data.preset == cfg.data.preset  # the run's own data
    assert st.paths.output_dir.endswith("/pretrain") and not st.test and not st.test_before_fit
    assert not has_pretrain_stage(st)


def test_places365_stage_brings_its_own_data(tmp_path):
    cfg = compose_cfg("train", ["experiment=paper_pitts30k", "data.root=/data/pitts",
                                "places365_root=/data/places365"], tmp_path)
    st = pretrain_stage_cfg(cfg)
    assert cfg.data.name == "pitts30k" and st.data.name == "places365"
    assert st.data.root == "/data/places365" and st.data.scenes.root == "/data/places365"
    assert list(st.task.image_size) == [224, 224] and st.trainer.max_epochs == 30


def test_none_drops_an_experiments_stage(tmp_path):
    cfg = compose_cfg("train", ["experiment=demo", "pretrain_stage=none"], tmp_path)
    assert not has_pretrain_stage(cfg)  # the experiment's leftover settings alone are no stage
    assert OmegaConf.select(cfg, "pretrain_stage.task.module") is None
