"""Backbone crops, weight loading (weights=PATH, init_from), freezing, pretrained failure; one module
and one YAML per backbone; checkpoints of the old single factory still load."""
from __future__ import annotations

import socket
import sys
import time
from pathlib import Path

import pytest
import torch
import torch.nn as nn
from hydra.utils import get_class
from omegaconf import OmegaConf

from src.models.backbones.base import Backbone, PretrainedWeightsError
from src.models.netvlad import NetVLAD
from src.models.place_model import PlaceModel, build_place_model, load_place_model
from src.utils.errors import DataError

SMALL_MSGC = dict(stem_channels=[8, 16], widths=[16, 16, 32, 32], strides=[1, 2, 1, 2], expansions=2, groups=4)
CONF = Path(__file__).resolve().parents[2] / "conf" / "backbone"
NAMES = ("vgg16", "alexnet", "mobilenetv3", "ghostnet", "msgc")
AGG = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}


def count_parameters(module: nn.Module, trainable_only: bool = False) -> int:
    return sum(p.numel() for p in module.parameters() if p.requires_grad or not trainable_only)


def build_backbone(name: str, **kwargs) -> Backbone:
    """The class named by ``conf/backbone/<name>.yaml``'s ``_target_``, with these arguments only."""
    return get_class(OmegaConf.load(CONF / f"{name}.yaml")["_target_"])(**kwargs)


@pytest.mark.parametrize("name", NAMES)
def test_each_yaml_names_the_class_of_its_own_module(name):
    target = OmegaConf.load(CONF / f"{name}.yaml")["_target_"]
    assert target.startswith(f"src.models.backbones.{name}.")
    assert issubclass(get_class(target), Backbone)


def test_a_new_backbone_is_one_module_and_one_config(tmp_path, monkeypatch):
    (tmp_path / "my_backbone.py").write_text(
        "import torch.nn as nn\n"
        "from src.models.backbones.base import Backbone\n"
        "class Tiny(Backbone):\n"
        "    def __init__(self, name='tiny', width=8, trainable_from=None):\n"
        "        super().__init__()\n"
        "        self.conv = nn.Conv2d(3, width, 3, stride=4)\n"
        "        self.out_channels = width\n"
        "        self.finish(None, None, trainable_from)\n"
        "    def layers(self):\n"
        "        return [('conv', self.conv)]\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    model = build_place_model({"_target_": "my_backbone.Tiny", "name": "tiny", "width": 6}, AGG).eval()
    assert model(torch.randn(2, 3, 32, 32)).shape == (2, 4 * 6)
    sys.modules.pop("my_backbone", None)


@pytest.mark.parametrize("name,dim,stride", [("vgg16", 512, 16), ("alexnet", 256, None), ("mobilenetv3", 960, 32),
                                             ("ghostnet", 960, 32), ("msgc", 384, 32)])
def test_output_channels_and_descriptor_dims(name, dim, stride):
    bb = build_backbone(name).eval()
    assert bb.out_channels == dim
    model = PlaceModel(bb, NetVLAD(64, dim)).eval()
    with torch.no_grad():
        f = model.features(torch.randn(2, 3, 96, 128))
        d = model(torch.randn(2, 3, 96, 128))
    assert f.shape[:2] == (2, dim)
    if stride:
        assert f.shape[2:] == (96 // stride, 128 // stride)
    assert d.shape == (2, 64 * dim) == (2, model.descriptor_dim)
    assert torch.allclose(d.norm(dim=1), torch.ones(2), atol=1e-4)


def test_crops_end_before_relu():
    vgg = build_backbone("vgg16")
    alex = build_backbone("alexnet")
    for bb, n in ((vgg, 29), (alex, 11)):
        assert len(bb.features) == n and isinstance(bb.features[-1], nn.Conv2d)
    with torch.no_grad():  # before the ReLU: negative responses survive
        assert (vgg.eval()(torch.randn(1, 3, 64, 64)) < 0).any()


def test_an_argument_the_backbone_does_not_take_fails_clearly():
    cfg = {**OmegaConf.to_container(OmegaConf.load(CONF / "vgg16.yaml")), "widths": [1]}
    with pytest.raises(ValueError, match=r"VGG16Backbone: .*unexpected keyword argument 'widths'"):
        build_place_model(cfg, AGG)
    with pytest.raises(ValueError, match="msgc has no ImageNet weights"):
        build_backbone("msgc", pretrained=True)


@pytest.mark.parametrize("name", ["msgc", "alexnet"])
def test_checkpoint_of_the_old_single_factory_still_loads(tmp_path, name):
    """model_cfg written before the one-module-per-backbone layout: ``src.models.backbones.build_backbone``."""
    old = {"_target_": "src.models.backbones.build_backbone", "name": name, "pretrained": False, "weights": None,
           "init_from": None, "trainable_from": None, **(SMALL_MSGC if name == "msgc" else {})}
    torch.manual_seed(5)
    bb = build_backbone(name, **{k: v for k, v in old.items() if k not in ("_target_", "name", "pretrained")})
    ref = PlaceModel(bb, NetVLAD(4, bb.out_channels)).eval()
    with torch.no_grad():
        for prm in ref.parameters():
            prm.add_(0.01 * torch.randn_like(prm))
    torch.save({"state_dict": {f"model.{k}": v for k, v in ref.state_dict().items()},
                "hyper_parameters": {"model_cfg": {"backbone": old, "aggregator": AGG}}}, tmp_path / "old.ckpt")
    model = load_place_model(tmp_path / "old.ckpt")
    assert type(model.backbone) is type(bb)
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))
    bad = {**old, "name": "resnet"}
    with pytest.raises(ValueError, match="name='resnet'.*none of vgg16, alexnet"):
        build_place_model(bad, AGG)


def test_weights_path_full_torchvision_state_dict(tmp_path):
    import torchvision

    torch.manual_seed(1)
    full = torchvision.models.mobilenet_v3_large()
    path = tmp_path / "mbv3_full.pth"
    torch.save(full.state_dict(), path)
    bb = build_backbone("mobilenetv3", weights=str(path))
    assert torch.equal(bb.features[3].block[0][0].weight, full.features[3].block[0][0].weight)
    assert torch.equal(bb.features[16][1].running_var, full.features[16][1].running_var)


def test_weights_path_full_timm_state_dict(tmp_path):
    import timm

    torch.manual_seed(2)
    full = timm.create_model("ghostnet_100")
    path = tmp_path / "ghost_full.pth"
    torch.save(full.state_dict(), path)  # includes conv_head / classifier, ignored
    bb = build_backbone("ghostnet", weights=str(path))
    assert torch.equal(bb.blocks[9][0].conv.weight, full.blocks[9][0].conv.weight)
    assert torch.equal(bb.conv_stem.weight, full.conv_stem.weight)


def test_weights_path_cropped_state_dict_and_errors(tmp_path):
    src = build_backbone("alexnet")
    path = tmp_path / "alex_cropped.pt"
    torch.save(src.state_dict(), path)
    bb = build_backbone("alexnet", weights=str(path))
    assert torch.equal(bb.features[10].weight, src.features[10].weight)
    with pytest.raises(DataError, match="file not found"):
        build_backbone("alexnet", weights=str(tmp_path / "missing.pt"))
    bad = tmp_path / "bad.pt"
    torch.save({k: v for k, v in src.state_dict().items() if not k.startswith("features.10")}, bad)
    with pytest.raises(DataError, match="missing"):
        build_backbone("alexnet", weights=str(bad))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="cannot be read"):
        build_backbone("alexnet", weights=str(junk))


def _assert_same_backbone(a: nn.Module, b: nn.Module) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_init_from_pretraining_finetuning_and_plain(tmp_path):
    torch.manual_seed(3)
    ref = build_backbone("msgc", **SMALL_MSGC)
    # Places365 pretraining LightningModule: self.backbone + self.head
    pre = {"state_dict": {**{f"backbone.{k}": v for k, v in ref.state_dict().items()},
                          "head.weight": torch.randn(365, 32), "head.bias": torch.zeros(365)},
           "hyper_parameters": {"lr": 0.1}, "epoch": 3}
    torch.save(pre, tmp_path / "pre.ckpt")
    # fine-tuning LightningModule: self.model = PlaceModel(...)
    pm = PlaceModel(ref, NetVLAD(8, 32))
    torch.save({"state_dict": {f"model.{k}": v for k, v in pm.state_dict().items()}}, tmp_path / "ft.ckpt")
    torch.save(ref.state_dict(), tmp_path / "plain.pt")
    for f in ("pre.ckpt", "ft.ckpt", "plain.pt"):
        torch.manual_seed(99)
        bb = build_backbone("msgc", init_from=str(tmp_path / f), **SMALL_MSGC)
        _assert_same_backbone(bb, ref)
    torch.save({"state_dict": {"head.weight": torch.zeros(3, 3)}}, tmp_path / "other.ckpt")
    with pytest.raises(DataError, match="no init_from backbone keys match"):
        build_backbone("msgc", init_from=str(tmp_path / "other.ckpt"), **SMALL_MSGC)
    with pytest.raises(DataError, match="another shape"):
        build_backbone("msgc", init_from=str(tmp_path / "pre.ckpt"),
                       **{**SMALL_MSGC, "widths": [16, 16, 32, 64]})


def test_trainable_from_freezes_and_keeps_bn_stats():
    vgg = build_backbone("vgg16", trainable_from="conv5")
    conv5 = 3 * (512 * 512 * 9 + 512)
    assert count_parameters(vgg, trainable_only=True) == conv5
    assert not vgg.features[0].weight.requires_grad and vgg.features[24].weight.requires_grad
    assert count_parameters(build_backbone("alexnet", trainable_from=10), trainable_only=True) == 256 * 256 * 9 + 256

    bb = build_backbone("msgc", trainable_from="block3", **SMALL_MSGC)
    frozen_bn = bb.net.blocks[1].expand.bn
    bb.train()
    assert not frozen_bn.training and bb.net.blocks[2].training
    before = frozen_bn.running_mean.clone()
    bb(torch.randn(2, 3, 32, 32))
    assert torch.equal(frozen_bn.running_mean, before)
    assert all(not p.requires_grad for p in bb.net.stem.parameters())
    with pytest.raises(ValueError, match="unknown trainable_from"):
        build_backbone("msgc", trainable_from="conv9", **SMALL_MSGC)


def _online(host: str) -> bool:
    try:
        with socket.create_connection((host, 443), timeout=2):
            return True
    except OSError:
        return False


@pytest.mark.parametrize("name,host", [("alexnet", "download.pytorch.org"), ("ghostnet", "huggingface.co")])
def test_pretrained_without_network_fails_fast_and_clearly(name, host, tmp_path, monkeypatch):
    if _online(host):
        pytest.skip(f"{host} reachable: a real download would start")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    monkeypatch.delenv("HF_HUB_OFFLINE", raising=False)
    t0 = time.perf_counter()
    with pytest.raises(PretrainedWeightsError, match="could not download.*backbone.weights=PATH") as err:
        build_backbone(name, pretrained=True)
    assert time.perf_counter() - t0 < 20
    assert "\n" not in str(err.value)
