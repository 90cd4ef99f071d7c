"""Review round 10 (extension), src.train's checks of the model config before any work
(:func:`src.training.validation.validate_train`):

* B4: a backbone / aggregator config with a nested ``_target_`` (``act: {_target_: torch.nn.GELU}``), Hydra's
  ``_partial_`` / ``_recursive_`` keys or a class outside conf/ trained to the end, and then every reader refused
  its checkpoint (src.models.place_model._check_checkpoint_targets): refused before training, one line naming
  the key.
* B6: a backbone YAML without ``name:`` (an optional label) was a ConfigAttributeError traceback.
* B7: resuming (``ckpt_path``) with another aggregator or other backbone options was a state_dict RuntimeError
  traceback after the data was prepared: the first differing key of the checkpoint's model config is one line.
"""
from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf, open_dict

from src.training.validation import validate_train
from src.utils.errors import DataError
from tests.conftest import compose_cfg


def _cfg(tmp_path, *opts):
    return compose_cfg("train", ["data.preset=tiny", *opts], tmp_path)


# --- B4 ---------------------------------------------------------------------------------------------------

def test_a_nested_target_in_the_backbone_is_refused_before_training(tmp_path):
    with pytest.raises(DataError) as e:
        validate_train(_cfg(tmp_path, "+backbone.act={_target_:torch.nn.GELU}"))
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith("backbone.act: holds a nested _target_ ('torch.nn.GELU'): a checkpoint may build only "
                          "its backbone class")
    assert "would be refused by every reader" in msg


def test_a_nested_target_in_a_list_and_in_the_aggregator_is_named(tmp_path):
    with pytest.raises(DataError, match=r"^backbone\.extra\[1\]: holds a nested _target_ \('torch\.nn\.ReLU'\)"):
        validate_train(_cfg(tmp_path, "+backbone.extra=[1,{_target_:torch.nn.ReLU}]"))
    with pytest.raises(DataError, match=r"^aggregator\.act: holds a nested _target_ \('torch\.nn\.GELU'\)"):
        validate_train(_cfg(tmp_path, "+aggregator.act={_target_:torch.nn.GELU}"))


def test_hydra_keys_and_foreign_classes_are_refused(tmp_path):
    with pytest.raises(DataError, match=r"^backbone: has Hydra's _partial_ key"):
        validate_train(_cfg(tmp_path, "+backbone._partial_=true"))
    with pytest.raises(DataError, match=r"^aggregator\._target_: 'torch\.nn\.Identity' is no aggregator class of "
                                        r"this project"):
        validate_train(_cfg(tmp_path, "aggregator._target_=torch.nn.Identity"))
    with pytest.raises(DataError, match=r"^backbone\._target_: 'torch\.nn\.Identity' is no backbone class"):
        validate_train(_cfg(tmp_path, "backbone._target_=torch.nn.Identity"))


def test_the_projects_own_models_pass(tmp_path):
    for opts in ((), ("backbone=alexnet",), ("backbone=vgg16", "backbone.pretrained=false",
                                           "backbone.trainable_from=null")):
        validate_train(_cfg(tmp_path, *opts))
    validate_train(_cfg(tmp_path, "task=pretrain", "+aggregator.act={_target_:torch.nn.GELU}"))  # unused there


# --- B6 ---------------------------------------------------------------------------------------------------

def _without_name(cfg):
    with open_dict(cfg):
        del cfg.backbone["name"]
    OmegaConf.set_struct(cfg, True)
    return cfg


def test_a_backbone_without_a_name_label_passes(tmp_path):
    validate_train(_without_name(_cfg(tmp_path)))


def test_a_backbone_without_a_name_is_named_by_its_class_in_messages(tmp_path):
    cfg = _without_name(_cfg(tmp_path, "backbone.trainable_from=block3"))
    with pytest.raises(DataError, match=r"^backbone\.trainable_from=block3 freezes .* of MSGCBackbone \("):
        validate_train(cfg)


# --- B7 ---------------------------------------------------------------------------------------------------

def _checkpoint(path, cfg, kind="finetune"):
    bb = OmegaConf.to_container(cfg.backbone, resolve=True)
    hp = ({"model_cfg": {"backbone": bb, "aggregator": OmegaConf.to_container(cfg.aggregator, resolve=True)}}
          if kind == "finetune" else {"backbone_cfg": bb})
    torch.save({"state_dict": {"model.w": torch.zeros(1)}, "optimizer_states": [{}], "hyper_parameters": hp,
                "epoch": 0, "global_step": 1}, path)
    return path


def test_resuming_with_the_same_model_passes(tmp_path):
    ck = _checkpoint(tmp_path / "last.ckpt", _cfg(tmp_path))
    validate_train(_cfg(tmp_path, f"ckpt_path={ck}"))
    # the weight sources are replaced by the checkpoint's weights (a pretraining stage's init_from is not re-run)
    validate_train(_cfg(tmp_path, f"ckpt_path={ck}", f"backbone.init_from={ck}", "aggregator.dim=384"))
    validate_train(_without_name(_cfg(tmp_path, f"ckpt_path={ck}")))


def test_resuming_with_another_aggregator_option_is_one_line(tmp_path):
    ck = _checkpoint(tmp_path / "last.ckpt", _cfg(tmp_path))
    with pytest.raises(DataError) as e:
        validate_train(_cfg(tmp_path, f"ckpt_path={ck}", "aggregator.num_clusters=16"))
    assert str(e.value) == (
        f"{ck}: ckpt_path: the checkpoint was trained with aggregator.num_clusters=64, this run has "
        "aggregator.num_clusters=16: resuming continues the checkpoint's network and optimiser state; resume with "
        "aggregator.num_clusters=64, or start a new run from its backbone weights with "
        "backbone.init_from=<the checkpoint> (no ckpt_path)")


def test_resuming_with_another_aggregator_class_names_its_config(tmp_path):
    cfg = _cfg(tmp_path)
    with open_dict(cfg):
        cfg.aggregator = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 8, "dim": None}
    ck = _checkpoint(tmp_path / "last.ckpt", cfg)
    with pytest.raises(DataError, match=r"trained with no aggregator\.alpha, this run has aggregator\.alpha=100\.0: "
                                        r".*resume with ~aggregator\.alpha,"):
        validate_train(_cfg(tmp_path, f"ckpt_path={ck}", "aggregator.num_clusters=8"))
    with open_dict(cfg):
        cfg.aggregator._target_ = "src.models.other.GeM"
    ck = _checkpoint(tmp_path / "gem.ckpt", cfg)
    with pytest.raises(DataError, match=r"trained with aggregator\._target_=src\.models\.other\.GeM, this run has "
                                        r"aggregator\._target_=src\.models\.netvlad\.NetVLAD"):
        validate_train(_cfg(tmp_path, f"ckpt_path={ck}"))


def test_resuming_with_other_backbone_options_is_one_line(tmp_path):
    ck = _checkpoint(tmp_path / "last.ckpt", _cfg(tmp_path))
    with pytest.raises(DataError, match=r"trained with backbone\.widths=\[48,96,192,384\], this run has "
                                        r"backbone\.widths=\[64,128,256,512\]: .*resume with "
                                        r"backbone\.widths=\[48,96,192,384\], or start a new run \(no ckpt_path\)$"):
        validate_train(_cfg(tmp_path, f"ckpt_path={ck}", "backbone.widths=[64,128,256,512]"))
    with pytest.raises(DataError, match=r"trained with backbone\.trainable_from=null, this run has "
                                        r"backbone\.trainable_from=block2"):
        validate_train(_cfg(tmp_path, f"ckpt_path={ck}", "backbone.trainable_from=block2"))
    with pytest.raises(DataError, match=r"trained with no backbone\.width, this run has backbone\.width=8: .*"
                                        r"resume with ~backbone\.width"):
        validate_train(_cfg(tmp_path, f"ckpt_path={ck}", "+backbone.width=8"))


def test_resuming_a_pretraining_run_compares_its_backbone(tmp_path):
    ck = _checkpoint(tmp_path / "last.ckpt", _cfg(tmp_path, "task=pretrain"), kind="pretrain")
    validate_train(_cfg(tmp_path, "task=pretrain", f"ckpt_path={ck}"))
    with pytest.raises(DataError, match=r"trained with backbone\.groups=8, this run has backbone\.groups=4"):
        validate_train(_cfg(tmp_path, "task=pretrain", f"ckpt_path={ck}", "backbone.groups=4"))
