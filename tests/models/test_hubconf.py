"""hubconf.py: torch.hub entry points load this project's checkpoints (source="local")."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from src.models.place_model import build_place_model
from src.utils.errors import DataError

REPO = Path(__file__).resolve().parents[2]
TINY_MSGC = {"_target_": "src.models.backbones.msgc.MSGCBackbone", "name": "msgc", "stem_channels": [8, 8, 16],
             "widths": [16, 16, 32, 32], "strides": [1, 2, 1, 2], "expansions": [1, 1, 1, 1], "groups": 4}
AGG = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}


def _write_ckpt(path: Path, backbone_cfg: dict) -> torch.nn.Module:
    torch.manual_seed(0)
    model = build_place_model(backbone_cfg, AGG)
    with torch.no_grad():  # non-default weights and BN statistics, so a load that drops them shows
        for p in model.parameters():
            p.add_(0.01 * torch.randn_like(p))
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
    sd = {f"model.{k}": v for k, v in model.state_dict().items()}
    torch.save({"state_dict": sd, "hyper_parameters": {"model_cfg": {"backbone": backbone_cfg, "aggregator": AGG}}},
               path)
    return model.eval()


def test_msgc_entry_point_returns_the_checkpoint_model_in_eval_mode(tmp_path):
    ref = _write_ckpt(tmp_path / "tiny.ckpt", TINY_MSGC)
    model = torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "tiny.ckpt"))
    assert not model.training
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        out, want = model(x), ref(x)
    assert out.shape == (2, 4 * 32)
    torch.testing.assert_close(out, want)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(2))


def test_entry_point_refuses_another_backbones_checkpoint(tmp_path):
    _write_ckpt(tmp_path / "tiny.ckpt", TINY_MSGC)
    with pytest.raises(DataError, match="holds a msgc model, not alexnet"):
        torch.hub.load(str(REPO), "alexnet_netvlad", source="local", ckpt=str(tmp_path / "tiny.ckpt"))
    with pytest.raises(DataError, match="checkpoint not found"):
        torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "missing.ckpt"))


def test_all_five_entry_points_exist_and_build_without_a_checkpoint():
    import importlib.util

    spec = importlib.util.spec_from_file_location("hubconf", REPO / "hubconf.py")
    hub = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hub)
    names = [n for n in dir(hub) if callable(getattr(hub, n)) and not n.startswith("_")]
    assert {"msgc_netvlad", "vgg16_netvlad", "alexnet_netvlad", "mobilenetv3_netvlad", "ghostnet_netvlad"} <= set(names)
    model = torch.hub.load(str(REPO), "alexnet_netvlad", source="local")
    assert not model.training
    with torch.no_grad():
        assert model(torch.randn(1, 3, 96, 96)).shape == (1, 64 * 256)


def test_entry_point_takes_a_checkpoint_of_the_old_single_factory(tmp_path):
    old = {**TINY_MSGC, "_target_": "src.models.backbones.build_backbone"}  # model_cfg written before the split
    ref = _write_ckpt(tmp_path / "old.ckpt", old)
    model = torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "old.ckpt"))
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))
    with pytest.raises(DataError, match="holds a msgc model, not vgg16"):
        torch.hub.load(str(REPO), "vgg16_netvlad", source="local", ckpt=str(tmp_path / "old.ckpt"))


def _hub_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("hubconf", REPO / "hubconf.py")
    hub = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hub)
    return hub


def test_url_checkpoints_with_the_same_file_name_get_separate_cache_entries(tmp_path, monkeypatch):
    import shutil

    (tmp_path / "run1").mkdir()
    (tmp_path / "run2").mkdir()
    ref1 = _write_ckpt(tmp_path / "run1" / "best.ckpt", TINY_MSGC)
    ck = torch.load(tmp_path / "run1" / "best.ckpt", weights_only=False)
    ck["state_dict"]["model.aggregator.centroids"] += 1.0  # run2: other weights, same file name
    torch.save(ck, tmp_path / "run2" / "best.ckpt")
    served = {f"https://example.org/{r}/best.ckpt": tmp_path / r / "best.ckpt" for r in ("run1", "run2")}
    downloads = []

    def fake_download(url, dst, hash_prefix=None, progress=True):
        downloads.append(url)
        shutil.copyfile(served[url], dst)

    old_dir = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path / "hub"))
    try:
        monkeypatch.setattr(torch.hub, "download_url_to_file", fake_download)
        hub = _hub_module()
        m1 = hub.msgc_netvlad(ckpt="https://example.org/run1/best.ckpt")
        m2 = hub.msgc_netvlad(ckpt="https://example.org/run2/best.ckpt")
        again = hub.msgc_netvlad(ckpt="https://example.org/run1/best.ckpt")  # cached: no third download
    finally:
        torch.hub.set_dir(old_dir)
    assert downloads == list(served)
    torch.testing.assert_close(m1.aggregator.centroids, ref1.aggregator.centroids)
    torch.testing.assert_close(m2.aggregator.centroids, ck["state_dict"]["model.aggregator.centroids"])
    torch.testing.assert_close(again.aggregator.centroids, ref1.aggregator.centroids)
    cached = sorted(p.name for p in (tmp_path / "hub" / "checkpoints" / "pdr_vpr").iterdir())
    assert len(cached) == 2 and all(n.startswith("best-") and n.endswith(".ckpt") for n in cached)


def test_failed_download_is_a_data_error(tmp_path, monkeypatch):
    from urllib.error import URLError

    def fail(url, dst, hash_prefix=None, progress=True):
        raise URLError("connection refused")

    old_dir = torch.hub.get_dir()
    torch.hub.set_dir(str(tmp_path / "hub"))
    try:
        monkeypatch.setattr(torch.hub, "download_url_to_file", fail)
        with pytest.raises(DataError, match="cannot be downloaded"):
            _hub_module().msgc_netvlad(ckpt="https://example.org/run1/best.ckpt")
    finally:
        torch.hub.set_dir(old_dir)


def test_wrong_entry_point_is_named_for_a_checkpoint_without_a_backbone_label(tmp_path):
    unlabelled = {k: v for k, v in TINY_MSGC.items() if k != "name"}  # the label is optional
    ref = _write_ckpt(tmp_path / "nolabel.ckpt", unlabelled)
    model = torch.hub.load(str(REPO), "msgc_netvlad", source="local", ckpt=str(tmp_path / "nolabel.ckpt"))
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(model(x), ref(x))
    with pytest.raises(DataError, match=r"holds a msgc model, not alexnet \(use the msgc_netvlad entry point\)"):
        torch.hub.load(str(REPO), "alexnet_netvlad", source="local", ckpt=str(tmp_path / "nolabel.ckpt"))
