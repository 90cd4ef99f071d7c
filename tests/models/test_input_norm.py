"""The model-carried colour normalisation (``input_norm``): built from config, saved and reloaded with the
checkpoint, and it makes the descriptor (nearly) blind to a per-channel gain and offset of the image."""
from __future__ import annotations

import torch

from src.models.place_model import build_place_model, load_place_model

BACKBONE = {"_target_": "src.models.backbones.msgc.MSGCBackbone", "name": "msgc", "stem_channels": [8, 8, 8],
            "widths": [8, 8, 16, 16], "expansions": [1, 1, 1, 1], "groups": 4}
AGG = {"_target_": "src.models.netvlad.NetVLAD", "num_clusters": 4, "dim": None}


def test_input_norm_removes_a_channel_gain_and_offset():
    torch.manual_seed(0)
    model = build_place_model(BACKBONE, AGG, input_norm={"eps": 1e-5}).eval()   # eps: only a flat image floor
    plain = build_place_model(BACKBONE, AGG).eval()
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith("input_norm.")})
    x = torch.randn(2, 3, 48, 64)
    gain, offset = torch.tensor([0.4, 0.6, 1.3]).view(1, 3, 1, 1), torch.tensor([-0.8, 0.2, 0.5]).view(1, 3, 1, 1)
    with torch.no_grad():
        d, d_shift = model(x), model(x * gain + offset)
        p, p_shift = plain(x), plain(x * gain + offset)
    assert torch.allclose(d, d_shift, atol=2e-3)            # normalised: the same place descriptor
    assert (p - p_shift).abs().max() > 10 * (d - d_shift).abs().max()   # without it the descriptor moves


def test_input_norm_travels_with_the_checkpoint(tmp_path):
    torch.manual_seed(1)
    model = build_place_model(BACKBONE, AGG, input_norm={"eps": 0.05}).eval()
    ckpt = {"state_dict": {f"model.{k}": v for k, v in model.state_dict().items()},
            "hyper_parameters": {"model_cfg": {"backbone": BACKBONE, "aggregator": AGG, "input_norm": {"eps": 0.05}}}}
    torch.save(ckpt, tmp_path / "m.ckpt")
    loaded = load_place_model(tmp_path / "m.ckpt")
    assert loaded.input_norm is not None
    x = torch.randn(1, 3, 48, 64)
    with torch.no_grad():
        assert torch.allclose(loaded(x), model(x))
