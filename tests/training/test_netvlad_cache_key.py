"""The NetVLAD init cache and the retrieval index cache are keyed by the architecture, not only the weights:
two MSGC backbones with other strides / dilations but identical weights shared one entry (a run silently
loaded another architecture's centroids / descriptors)."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch
from torch.utils.data import Dataset

from src.models.backbones.msgc import MSGCBackbone
from src.models.place_model import build_place_model
from src.retrieval.index import architecture_fingerprint, model_fingerprint
from src.training.netvlad_setup import init_netvlad, weights_fingerprint

# block widths change where the strides differ, so both configs have the same layers and weight shapes
ARCH = {"stem_channels": [8, 16], "widths": [16, 32, 32, 64], "groups": 4}
A = {"strides": [1, 2, 1, 2], "dilations": [1, 2, 3]}
B = {"strides": [1, 1, 1, 1], "dilations": [1, 4, 8]}
AGG = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}


def _model(arch: dict):
    torch.manual_seed(0)
    bcfg = {"_target_": "src.models.backbones.msgc.MSGCBackbone", "name": "msgc", **ARCH, **arch}
    return build_place_model(bcfg, AGG).eval()


class _Images(Dataset):
    def __init__(self, n: int):
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int):
        g = torch.Generator().manual_seed(i)
        return torch.rand(3, 48, 64, generator=g), i


class _DM:
    """What init_netvlad uses of a VPRDataModule."""

    image_size, eval_batch_size, num_workers = (48, 64), 4, 0

    def __init__(self, paths):
        self._src = SimpleNamespace(db_paths=paths)

    def source(self, split):
        return self._src

    def image_dataset(self, paths, train=False, split="train"):
        return _Images(len(paths))


KW = dict(num_descriptors=200, num_images=4, seed=0, dataset_name="synthetic", backbone_name="msgc")


def test_netvlad_init_cache_key_holds_the_architecture(tmp_path):
    dm = _DM([str(tmp_path / f"img{i}.png") for i in range(4)])
    a, b = _model(A), _model(B)
    assert weights_fingerprint(a.backbone) == weights_fingerprint(b.backbone)        # the same weights ...
    with torch.no_grad():
        x = torch.zeros(1, 3, 48, 64)
        assert a.features(x).shape != b.features(x).shape                            # ... other features
    ra = init_netvlad(a, dm, cache_dir=tmp_path / "cache", **KW)
    rb = init_netvlad(b, dm, cache_dir=tmp_path / "cache", **KW)
    assert ra["cache_path"] != rb["cache_path"]
    assert len(list((tmp_path / "cache" / "netvlad_init").glob("*.npz"))) == 2
    own = _model(B)                                                                  # config B's own k-means
    r_own = init_netvlad(own, dm, cache_dir=None, **KW)
    assert rb["alpha"] == r_own["alpha"]
    torch.testing.assert_close(b.aggregator.centroids, own.aggregator.centroids)
    assert not torch.allclose(a.aggregator.centroids, b.aggregator.centroids)
    again = _model(B)                                                                # the same config: a cache hit
    assert init_netvlad(again, dm, cache_dir=tmp_path / "cache", **KW)["cache_path"] == rb["cache_path"]
    torch.testing.assert_close(again.aggregator.centroids, own.aggregator.centroids)


def test_architecture_fingerprint_ignores_where_the_weights_come_from(tmp_path):
    torch.manual_seed(0)
    ref = MSGCBackbone(**ARCH, **A)
    path = tmp_path / "w.pt"
    torch.save(ref.state_dict(), path)
    fp = architecture_fingerprint(ref)
    assert architecture_fingerprint(MSGCBackbone(**ARCH, **A, weights=str(path))) == fp
    assert architecture_fingerprint(MSGCBackbone(**ARCH, **A, trainable_from="block2")) == fp
    assert architecture_fingerprint(MSGCBackbone(**ARCH, **B)) != fp
    assert architecture_fingerprint(MSGCBackbone(**ARCH, strides=A["strides"], dilations=B["dilations"])) != fp


def test_index_model_fingerprint_holds_the_architecture():
    a, b = _model(A), _model(B)
    x = torch.rand(1, 3, 48, 64)
    with torch.no_grad():
        assert not np.allclose(a(x).numpy(), b(x).numpy())
    assert model_fingerprint(a) != model_fingerprint(b)
    assert model_fingerprint(a) == model_fingerprint(_model(A))
