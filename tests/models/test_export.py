"""build_place_model / load_place_model contract and ONNX / TorchScript export parity."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from src.models.export import export_model
from src.models.pca import PCAWhitening
from src.models.place_model import build_place_model, load_place_model
from src.utils.errors import DataError

REPO = Path(__file__).resolve().parents[2]
BACKBONE = {"_target_": "src.models.backbones.msgc.MSGCBackbone", "name": "msgc", "pretrained": False,
            "weights": None, "init_from": None, "trainable_from": None,
            "stem_channels": [8, 16, 16], "widths": [16, 16, 32, 32], "strides": [1, 2, 1, 2],
            "expansions": 2, "groups": 4, "dilations": [1, 2, 3]}
AGGREGATOR = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 8, "dim": None}


def _write_ckpt(path: Path, with_pca: bool = False) -> torch.nn.Module:
    torch.manual_seed(0)
    model = build_place_model(BACKBONE, AGGREGATOR, pca_dim=16 if with_pca else None)
    with torch.no_grad():  # non-trivial BN statistics and assignment bias
        for m in model.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.normal_(0, 0.1)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
        model.aggregator.conv.bias.normal_()
    if with_pca:
        with torch.no_grad():
            model.eval()
            descs = model.aggregator(model.features(torch.randn(40, 3, 64, 64)))
        model.pca.fit(descs)
    ckpt = {"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()},
            "hyper_parameters": {"model_cfg": {"backbone": BACKBONE, "aggregator": AGGREGATOR}, "lr": 1e-3},
            "epoch": 1}
    torch.save(ckpt, path)
    return model.eval()


def test_build_fills_aggregator_dim_and_rejects_mismatch():
    m = build_place_model(BACKBONE, AGGREGATOR)
    assert m.aggregator.dim == m.backbone.out_channels == 32
    assert m.descriptor_dim == 8 * 32
    with pytest.raises(ValueError, match="does not match"):
        build_place_model(BACKBONE, {**AGGREGATOR, "dim": 64})
    with pytest.raises(ValueError, match="name='resnet'.* is none of"):  # a checkpoint of the old factory
        build_place_model({**BACKBONE, "_target_": "src.models.backbones.build_backbone", "name": "resnet"}, AGGREGATOR)


def test_repository_yamls_build(tmp_path):
    from omegaconf import OmegaConf

    agg = OmegaConf.load(REPO / "conf/aggregator/netvlad.yaml")
    assert agg.dim is None
    for name in ("alexnet", "mobilenetv3", "ghostnet", "msgc"):
        cfg = OmegaConf.load(REPO / f"conf/backbone/{name}.yaml")
        assert {"name", "pretrained", "weights", "init_from", "trainable_from"} <= set(cfg)
        m = build_place_model(cfg, agg)
        assert m.aggregator.dim == m.backbone.out_channels


def test_load_place_model_roundtrip_and_errors(tmp_path):
    ref = _write_ckpt(tmp_path / "ft.ckpt", with_pca=True)
    model = load_place_model(tmp_path / "ft.ckpt")
    assert not model.training and isinstance(model.pca, PCAWhitening) and model.descriptor_dim == 16
    x = torch.randn(2, 3, 64, 80)
    with torch.no_grad():
        assert torch.allclose(model(x), ref(x), atol=1e-6)
    with pytest.raises(DataError, match="checkpoint not found"):
        load_place_model(tmp_path / "missing.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"junk")
    with pytest.raises(DataError, match="cannot be read"):
        load_place_model(tmp_path / "junk.ckpt")
    torch.save({"state_dict": {}}, tmp_path / "nohp.ckpt")
    with pytest.raises(DataError, match="model_cfg"):
        load_place_model(tmp_path / "nohp.ckpt")
    bad = torch.load(tmp_path / "ft.ckpt", weights_only=False)
    bad["hyper_parameters"]["model_cfg"]["backbone"] = {**BACKBONE, "widths": [16, 16, 32, 48]}
    torch.save(bad, tmp_path / "bad.ckpt")
    with pytest.raises(DataError, match="do not fit"):
        load_place_model(tmp_path / "bad.ckpt")


def test_onnx_export_matches_torch(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    import numpy as np

    ref = _write_ckpt(tmp_path / "ft.ckpt")
    model = load_place_model(tmp_path / "ft.ckpt")
    info = export_model(model, tmp_path / "m.onnx", "onnx", image_size=(64, 64))
    assert info["max_cosine_distance"] < 1e-4 and info["descriptor_dim"] == 256
    # independent check at another batch and image size (dynamic axes)
    sess = ort.InferenceSession(str(tmp_path / "m.onnx"), providers=["CPUExecutionProvider"])
    x = torch.randn(3, 3, 96, 128)
    out = sess.run(None, {"images": x.numpy()})[0]
    with torch.no_grad():
        exp = ref(x).numpy()
    cos = (out * exp).sum(1) / np.linalg.norm(out, axis=1) / np.linalg.norm(exp, axis=1)
    assert out.shape == (3, 256) and np.all(1 - cos < 1e-4)


@pytest.mark.filterwarnings("ignore::FutureWarning")
def test_fused_torchscript_export_matches(tmp_path):
    ref = _write_ckpt(tmp_path / "ft.ckpt")
    model = load_place_model(tmp_path / "ft.ckpt")
    model.backbone.fuse_dilations()
    info = export_model(model, tmp_path / "m.pt", "torchscript", image_size=(64, 64))
    assert info["max_cosine_distance"] < 1e-4
    x = torch.randn(1, 3, 64, 96)
    with torch.no_grad():
        assert torch.nn.functional.cosine_similarity(torch.jit.load(str(tmp_path / "m.pt"))(x), ref(x)).min() > 1 - 1e-4


def test_export_cli(tmp_path):
    _write_ckpt(tmp_path / "ft.ckpt")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "src.export", f"ckpt_path={tmp_path / 'ft.ckpt'}", "format=onnx",
           f"output={tmp_path / 'out' / 'desc.onnx'}", "image_size=[64,64]"]
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "desc.onnx").is_file() and "cosine distance" in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "src.export", f"ckpt_path={tmp_path / 'nope.ckpt'}"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=180)
    assert bad.returncode != 0 and "nope.ckpt: checkpoint not found" in bad.stderr


def _export_cfg(**over):
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(REPO / "conf/export.yaml")
    cfg.pop("defaults")
    cfg.pop("hydra")
    cfg.image_size = [64, 64]
    for k, v in over.items():
        cfg[k] = v
    return cfg


def test_export_refuses_to_overwrite_its_own_checkpoint(tmp_path, monkeypatch):
    from src.models.export import run_export

    _write_ckpt(tmp_path / "model.pt")  # a checkpoint named like a TorchScript file
    before = (tmp_path / "model.pt").read_bytes()
    # the default output (checkpoint path with .pt), the same path given explicitly, relatively, via a link
    (tmp_path / "link.pt").symlink_to(tmp_path / "model.pt")
    monkeypatch.chdir(tmp_path)
    for output in (None, str(tmp_path / "model.pt"), "model.pt", str(tmp_path / "sub" / ".." / "model.pt"),
                   str(tmp_path / "link.pt")):
        with pytest.raises(DataError, match="overwrite the input checkpoint") as err:
            run_export(_export_cfg(ckpt_path=str(tmp_path / "model.pt"), format="torchscript", output=output))
        assert err.value.path == (output or str(tmp_path / "model.pt"))
    assert (tmp_path / "model.pt").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.pt", "model.pt"]


class _ShapeBranch(torch.nn.Module):
    """Eager output flips sign above 64 px high; tracing at 64 px freezes the other branch."""

    def forward(self, x):
        y = x.mean((2, 3)) + 1.0
        if x.shape[2] > 64:
            y = -y
        return torch.nn.functional.normalize(y, dim=1)


@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_failed_parity_check_leaves_the_previous_file_and_no_temporary(tmp_path, fmt):
    if fmt == "onnx":
        pytest.importorskip("onnxruntime")
    out = tmp_path / f"m.{'onnx' if fmt == 'onnx' else 'pt'}"
    with pytest.raises(DataError, match="differs from torch") as err:
        export_model(_ShapeBranch(), out, fmt, image_size=(64, 64))
    assert err.value.path == str(out)
    assert list(tmp_path.iterdir()) == []  # the unverified export never reached its final path
    out.write_bytes(b"an earlier good export")
    with pytest.raises(DataError, match="differs from torch"):
        export_model(_ShapeBranch(), out, fmt, image_size=(64, 64))
    assert out.read_bytes() == b"an earlier good export" and list(tmp_path.iterdir()) == [out]
    info = export_model(_ShapeBranch(), out, fmt, image_size=(64, 64), check=False)  # unchecked: written
    assert "max_cosine_distance" not in info and out.read_bytes() != b"an earlier good export"
