"""MSGC module / ECA / block / network behaviour."""
from __future__ import annotations

import math

import pytest
import torch
import torch.nn as nn

from src.models.backbones.msgc import ECA, MSGCBlock, MSGCModule, MSGCNet, eca_kernel_size


def test_msgc_module_channels_are_pointwise_plus_grouped():
    m = MSGCModule(32, 48, groups=4, dilations=(1, 2, 3), pointwise_channels=16)
    y = m(torch.randn(2, 32, 9, 11))
    assert y.shape == (2, 48, 9, 11)
    assert m.pointwise.out_channels + m.dilated[0].out_channels == 48
    assert (m.pointwise_channels, m.grouped_channels) == (16, 32)
    # one 3x3 group conv per dilation, same output width, padding keeps the size
    assert [c.dilation for c in m.dilated] == [(1, 1), (2, 2), (3, 3)]
    assert all(c.groups == 4 and c.kernel_size == (3, 3) for c in m.dilated)


def test_msgc_module_sums_dilated_branches_and_concatenates_pointwise():
    torch.manual_seed(0)
    m = MSGCModule(8, 12, groups=2, dilations=(1, 3), act=False).eval()
    x = torch.randn(1, 8, 10, 10)
    with torch.no_grad():
        expected = torch.cat([m.pointwise(x), m.dilated[0](x) + m.dilated[1](x)], dim=1)
        assert torch.allclose(m(x), m.bn(expected), atol=1e-6)


def test_msgc_module_rejects_bad_groups_and_dilations():
    with pytest.raises(ValueError, match="groups"):
        MSGCModule(10, 16, groups=4)
    with pytest.raises(ValueError, match="dilations"):
        MSGCModule(8, 16, groups=4, dilations=(1, 1))


@pytest.mark.parametrize("c,k", [(16, 3), (64, 3), (128, 5), (256, 5), (512, 5), (1024, 5)])
def test_eca_kernel_size_formula(c, k):
    t = int(abs(math.log2(c) / 2 + 0.5))
    assert eca_kernel_size(c) == (t if t % 2 else t + 1) == k


def test_eca_weights_in_unit_interval_and_reweight_channels():
    torch.manual_seed(0)
    eca = ECA(64)
    nn.init.normal_(eca.conv.weight, std=3.0)  # large weights still stay inside (0, 1)
    x = torch.randn(3, 64, 5, 7) * 10
    att = eca.attention(x)
    assert att.shape == (3, 64, 1, 1)
    assert torch.all(att > 0) and torch.all(att < 1)
    assert torch.allclose(eca(x), x * att)
    assert eca.conv.kernel_size == (eca_kernel_size(64),)


@pytest.mark.parametrize("stride", [1, 2])
def test_block_shapes_and_projected_residual(stride):
    b = MSGCBlock(16, 32, stride=stride, expansion=2, groups=4)
    y = b(torch.randn(2, 16, 12, 12))
    assert y.shape == (2, 32, 12 // stride, 12 // stride)
    assert isinstance(b.shortcut, nn.Sequential)  # shape changes -> projection
    same = MSGCBlock(16, 16, stride=1, expansion=2, groups=4)
    assert isinstance(same.shortcut, nn.Identity)
    assert b.spatial[0].stride == (stride, stride) and b.spatial[0].groups == b.mid_channels


def test_gradients_reach_every_msgc_parameter():
    torch.manual_seed(0)
    net = MSGCNet(stem_channels=[8, 16], widths=[16, 32, 32, 48], strides=[1, 2, 1, 2], expansions=2, groups=4)
    net.train()
    y = net(torch.randn(2, 3, 64, 64))
    (y.square().mean() + y.mean()).backward()
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.any(p.grad != 0)]
    assert not missing, missing


def test_default_network_layout():
    net = MSGCNet().eval()
    assert net.out_channels == 384
    assert [b.stride for b in net.blocks] == [1, 2, 1, 2]
    with torch.no_grad():
        assert net(torch.randn(1, 3, 224, 224)).shape == (1, 384, 7, 7)
        assert net(torch.randn(1, 3, 480, 640)).shape == (1, 384, 15, 20)


def test_fused_dilations_match_canonical():
    torch.manual_seed(0)
    net = MSGCNet(stem_channels=[8, 16], widths=[16, 32, 32, 48], strides=[1, 2, 1, 2], expansions=2,
                  groups=4).eval()
    x = torch.randn(2, 3, 48, 64)
    with torch.no_grad():
        ref = net(x)
        net.fuse_dilations()
        fused = net(x)
    assert torch.allclose(ref, fused, atol=1e-5, rtol=1e-4)
    assert all(m.fused.kernel_size == (7, 7) for m in net.modules() if isinstance(m, MSGCModule))
