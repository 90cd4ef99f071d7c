"""MSGC-Net: multi-scale group convolution backbone.

Building blocks
---------------
``MSGCModule``
    The input ``X`` (``C_in`` channels) goes through two parallel branches:

    * ``X_P``: a point-wise 1x1 convolution of the whole input. It keeps the previous layer's
      information (a cheap, dense channel mix).
    * ``X_GD``: the input split into ``g`` channel groups; for every dilation rate ``d`` in the
      set ``D`` a 3x3 group convolution with dilation ``d`` (padding ``d``, same spatial size)
      runs in parallel and the outputs are **summed** over ``d``:
      ``X_GD = sum_{d in D} GConv3x3_d(X)``.

    Output ``Cat{X_P, X_GD}`` along channels, then BatchNorm and (optionally) ReLU. The output
    channel count is ``pointwise_channels + grouped_channels``.

``ECA`` (scale attention)
    Global average pooling, a 1-D convolution across the channel axis with ECA's adaptive kernel
    size ``k = odd(|log2(C)/gamma + b/gamma|)`` (``gamma=2, b=1``), sigmoid, channel re-weighting.
    The attention weights lie in (0, 1).

``MSGCBlock``
    ``MSGCModule`` (expansion ``C_in -> C_mid``, BN+ReLU) -> 3x3 group convolution with stride
    ``S`` for spatial compression (BN+ReLU) -> ``MSGCModule`` (projection ``C_mid -> C_out``, BN,
    linear) -> ECA -> ``+ shortcut`` -> ReLU. The shortcut is the identity, or a 1x1 convolution
    with stride ``S`` plus BN when the shape changes (projected residual).

``MSGCNet``
    A stem (3x3 convolutions with stride 2, BN, ReLU), then four cascaded ``MSGCBlock`` with
    alternating strides. ``out_channels`` is the width of the last block (the local descriptor
    dimension consumed by NetVLAD).

The default hyper-parameters (see ``conf/backbone/msgc.yaml``) were chosen so that
MSGC-NetVLAD (K=64) counts 1.11 M parameters and ~181 M MACs at 3x224x224 under the paper's
thop convention (see :mod:`src.models.complexity`). :class:`MSGCBackbone` is ``MSGCNet`` as a
:class:`~src.models.backbones.base.Backbone` (weights, freezing), the ``_target_`` of
``conf/backbone/msgc.yaml``.

Deployment
----------
:meth:`MSGCModule.fuse_dilations` (and :meth:`MSGCNet.fuse_dilations`) replaces the parallel
dilated branches by one mathematically identical convolution with a ``(2*max(D)+1)`` kernel
whose non-zero taps sit on the dilated positions. It is used only for speed experiments; the
canonical (unfused) form is the one that is trained and counted.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from src.models.backbones.base import Backbone


def eca_kernel_size(channels: int, gamma: float = 2.0, b: float = 1.0) -> int:
    """ECA's adaptive kernel size ``k = odd(|log2(C)/gamma + b/gamma|)``.

    ``odd(t)`` is the nearest odd integer not smaller than ``int(t)`` (the reference ECA code:
    ``t = int(abs(...)); k = t if t % 2 else t + 1``).
    """
    t = int(abs(math.log2(channels) / gamma + b / gamma))
    return t if t % 2 else t + 1


class ECA(nn.Module):
    """Efficient channel attention (scale attention).

    Parameters
    ----------
    channels : int
        Number of channels ``C``; fixes the 1-D kernel size via :func:`eca_kernel_size`.
    gamma, b : float
        ECA's kernel-size mapping constants.
    """

    def __init__(self, channels: int, gamma: float = 2.0, b: float = 1.0) -> None:
        super().__init__()
        self.channels = int(channels)
        self.kernel_size = eca_kernel_size(channels, gamma, b)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.conv = nn.Conv1d(1, 1, self.kernel_size, padding=self.kernel_size // 2, bias=False)
        self.gate = nn.Sigmoid()

    def attention(self, x: torch.Tensor) -> torch.Tensor:
        """Channel weights ``(B, C, 1, 1)`` in (0, 1)."""
        y = self.pool(x)  # (B, C, 1, 1)
        y = self.conv(y.flatten(2).transpose(1, 2))  # (B, 1, C)
        return self.gate(y).transpose(1, 2).unsqueeze(-1)  # (B, C, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.attention(x)


class MSGCModule(nn.Module):
    """Multi-scale group convolution module: ``BN(Cat{X_P, sum_d GConv_d(X)})`` (+ ReLU).

    Parameters
    ----------
    in_channels, out_channels : int
        Input / output channels.
    groups : int
        Number of channel groups ``g`` of the dilated group convolutions; must divide
        ``in_channels`` and the grouped branch width.
    dilations : sequence of int
        Dilation rates ``D``; one parallel 3x3 group convolution per rate, outputs summed.
    pointwise_channels : int, optional
        Width of the point-wise branch ``X_P``; default ``out_channels // 2``. The grouped
        branch gets the rest.
    act : bool
        Apply ReLU after the BatchNorm (False for the linear projection module).
    """

    def __init__(self, in_channels: int, out_channels: int, groups: int = 4,
                 dilations: Sequence[int] = (1, 2, 3), pointwise_channels: int | None = None,
                 act: bool = True) -> None:
        super().__init__()
        dilations = tuple(int(d) for d in dilations)
        if not dilations or any(d < 1 for d in dilations) or len(set(dilations)) != len(dilations):
            raise ValueError(f"MSGCModule: dilations must be distinct positive integers, got {dilations}")
        pw = out_channels // 2 if pointwise_channels is None else int(pointwise_channels)
        gc = out_channels - pw
        if not 0 < pw < out_channels:
            raise ValueError(f"MSGCModule: pointwise_channels={pw} must lie in (0, {out_channels})")
        if in_channels % groups or gc % groups:
            raise ValueError(f"MSGCModule: groups={groups} must divide in_channels={in_channels} "
                             f"and the grouped branch width {gc}")
        self.in_channels, self.out_channels = int(in_channels), int(out_channels)
        self.pointwise_channels, self.grouped_channels = pw, gc
        self.groups, self.dilations = int(groups), dilations
        self.pointwise = nn.Conv2d(in_channels, pw, 1, bias=False)
        self.dilated = nn.ModuleList(
            nn.Conv2d(in_channels, gc, 3, padding=d, dilation=d, groups=groups, bias=False)
            for d in dilations)
        self.fused: nn.Conv2d | None = None
        self.bn = nn.BatchNorm2d(out_channels)
        self.act = nn.ReLU(inplace=True) if act else nn.Identity()

    def grouped_branch(self, x: torch.Tensor) -> torch.Tensor:
        """``X_GD = sum_{d in D} GConv3x3_d(X)``."""
        if self.fused is not None:
            return self.fused(x)
        out = self.dilated[0](x)
        for conv in self.dilated[1:]:
            out = out + conv(x)
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.cat([self.pointwise(x), self.grouped_branch(x)], dim=1)
        return self.act(self.bn(y))

    @torch.no_grad()
    def fuse_dilations(self) -> None:
        """Replace the parallel dilated convolutions by one identical ``(2*max(D)+1)`` conv.

        ``sum_d conv_{3x3, dil d}(X)`` equals one convolution whose kernel has the weights of
        branch ``d`` at the taps ``(c + i*d, c + j*d)``, ``i, j in {-1, 0, 1}`` (centre ``c``).
        Inference-only; the branch parameters stay (unused) so a state dict still loads.
        """
        r = max(self.dilations)
        k = 2 * r + 1
        ref = self.dilated[0].weight
        w = torch.zeros(ref.shape[0], ref.shape[1], k, k, dtype=ref.dtype, device=ref.device)
        for d, conv in zip(self.dilations, self.dilated):
            idx = [r - d, r, r + d]
            for a in range(3):
                for b in range(3):
                    w[:, :, idx[a], idx[b]] += conv.weight[:, :, a, b]
        fused = nn.Conv2d(self.in_channels, self.grouped_channels, k, padding=r, groups=self.groups,
                          bias=False).to(ref.device, ref.dtype)
        fused.weight.copy_(w)
        fused.weight.requires_grad_(False)
        self.fused = fused


class MSGCBlock(nn.Module):
    """MSGC block: MSGC expansion -> strided group conv -> MSGC projection -> ECA -> residual.

    Parameters
    ----------
    in_channels, out_channels : int
        Block input / output channels.
    stride : int
        1 or 2 (spatial compression in the middle group convolution and in the shortcut).
    expansion : float
        Bottleneck expansion: ``C_mid = make_divisible(expansion * in_channels, 2 * groups)``.
    groups : int
        Channel groups of the MSGC dilated convolutions.
    spatial_groups : int or None
        Groups of the middle 3x3 convolution; ``None`` = depth-wise (``C_mid`` groups).
    dilations : sequence of int
        Dilation set ``D`` of both MSGC modules.
    pointwise_ratio : float
        Share of each MSGC module's output given to the point-wise branch.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1, expansion: float = 2.0,
                 groups: int = 4, spatial_groups: int | None = None,
                 dilations: Sequence[int] = (1, 2, 3), pointwise_ratio: float = 0.5) -> None:
        super().__init__()
        if stride not in (1, 2):
            raise ValueError(f"MSGCBlock: stride must be 1 or 2, got {stride}")
        mid = _make_divisible(expansion * in_channels, 2 * groups)
        sg = mid if spatial_groups is None else int(spatial_groups)
        if mid % sg:
            raise ValueError(f"MSGCBlock: spatial_groups={sg} must divide the expanded width {mid}")
        self.in_channels, self.out_channels, self.mid_channels, self.stride = \
            int(in_channels), int(out_channels), mid, int(stride)
        self.expand = MSGCModule(in_channels, mid, groups, dilations,
                                 _split(mid, pointwise_ratio, groups), act=True)
        self.spatial = nn.Sequential(
            nn.Conv2d(mid, mid, 3, stride=stride, padding=1, groups=sg, bias=False),
            nn.BatchNorm2d(mid), nn.ReLU(inplace=True))
        self.project = MSGCModule(mid, out_channels, groups, dilations,
                                  _split(out_channels, pointwise_ratio, groups), act=False)
        self.eca = ECA(out_channels)
        if stride == 1 and in_channels == out_channels:
            self.shortcut: nn.Module = nn.Identity()
        else:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_channels))
        self.act = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.eca(self.project(self.spatial(self.expand(x))))
        return self.act(y + self.shortcut(x))


class MSGCNet(nn.Module):
    """Stem + four cascaded MSGC blocks; produces the local feature map for NetVLAD.

    Parameters
    ----------
    stem_channels : sequence of int
        Output widths of the stem's 3x3 stride-2 convolutions (each followed by BN + ReLU).
    widths : sequence of int
        Output channels of the MSGC blocks (4 in the paper's design).
    strides : sequence of int
        Stride of each block (alternating 1/2).
    expansions : float or sequence of float
        Bottleneck expansion of each block.
    groups : int or sequence of int
        Channel groups of the MSGC dilated convolutions, per block.
    spatial_groups : int, None or sequence
        Groups of each block's strided 3x3 convolution (None = depth-wise).
    dilations : sequence of int
        Dilation set ``D`` shared by all modules.
    pointwise_ratio : float
        Share of each MSGC module's output channels produced by the point-wise branch.
    """

    def __init__(self, stem_channels: Sequence[int] = (16, 32, 48), widths: Sequence[int] = (48, 96, 192, 384),
                 strides: Sequence[int] = (1, 2, 1, 2), expansions: float | Sequence[float] = (2, 2, 3, 3),
                 groups: int | Sequence[int] = 8, spatial_groups: int | None | Sequence[int | None] = None,
                 dilations: Sequence[int] = (1, 2, 3), pointwise_ratio: float = 0.5) -> None:
        super().__init__()
        stem_channels = [int(c) for c in _as_list(stem_channels, None)]
        widths = [int(w) for w in widths]
        n = len(widths)
        strides = [int(s) for s in _as_list(strides, n)]
        expansions = [float(e) for e in _as_list(expansions, n)]
        groups = [int(g) for g in _as_list(groups, n)]
        spatial_groups = _as_list(spatial_groups, n)
        if not stem_channels or n == 0:
            raise ValueError("MSGCNet: stem_channels and widths must be non-empty")
        layers: list[nn.Module] = []
        c = 3
        for sc in stem_channels:
            layers += [nn.Conv2d(c, sc, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(sc),
                       nn.ReLU(inplace=True)]
            c = sc
        self.stem = nn.Sequential(*layers)
        blocks = []
        for w, s, e, g, sg in zip(widths, strides, expansions, groups, spatial_groups):
            blocks.append(MSGCBlock(c, w, s, e, g, sg, dilations, pointwise_ratio))
            c = w
        self.blocks = nn.Sequential(*blocks)
        self.out_channels = c
        self.dilations = tuple(int(d) for d in dilations)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.blocks(self.stem(x))

    def fuse_dilations(self) -> "MSGCNet":
        """Fuse the dilated branches of every MSGC module (inference speed-up; see module doc)."""
        for m in self.modules():
            if isinstance(m, MSGCModule):
                m.fuse_dilations()
        return self



class MSGCBackbone(Backbone):
    """:class:`MSGCNet` as a backbone (layers ``net.stem``, ``net.blocks.N``; stages ``stem``, ``block1..``).

    ``name`` is the config's label and builds nothing; ``pretrained``, ``weights``, ``init_from``,
    ``trainable_from``: see :mod:`src.models.backbones.base` (there are no ImageNet weights for
    MSGC); the rest are :class:`MSGCNet`'s architecture arguments.
    """

    def __init__(self, name: str = "msgc", pretrained: bool = False, weights: str | None = None,
                 init_from: str | None = None, trainable_from: int | str | None = None, **arch) -> None:
        if pretrained:
            raise ValueError("backbone msgc has no ImageNet weights; use backbone.init_from=CKPT "
                             "(Places365 pretraining) or backbone.weights=PATH")
        super().__init__()
        self.net = MSGCNet(**arch)
        self.out_channels = self.net.out_channels
        self.stages = {"stem": 0, **{f"block{i + 1}": i + 1 for i in range(len(self.net.blocks))}}
        self.finish(weights, init_from, trainable_from)

    def layers(self) -> list[tuple[str, nn.Module]]:
        return [("net.stem", self.net.stem)] + [(f"net.blocks.{n}", m) for n, m in self.net.blocks.named_children()]

    def fuse_dilations(self) -> "MSGCBackbone":
        """Inference speed-up, see :meth:`MSGCNet.fuse_dilations`."""
        self.net.fuse_dilations()
        return self


def _make_divisible(v: float, divisor: int) -> int:
    """Round ``v`` to the nearest multiple of ``divisor`` (never below ``divisor``)."""
    return max(divisor, int(round(v / divisor)) * divisor)


def _split(channels: int, ratio: float, groups: int) -> int:
    """Point-wise branch width: ``ratio*channels``, rounded so the grouped rest divides by ``groups``."""
    gc = max(groups, int(round(channels * (1.0 - ratio) / groups)) * groups)
    if gc >= channels:
        raise ValueError(f"MSGC: {channels} channels leave no point-wise branch with groups={groups} "
                         f"and pointwise_ratio={ratio}")
    return channels - gc


def _as_list(v, n: int | None) -> list:
    if isinstance(v, (list, tuple)) or (hasattr(v, "__iter__") and not isinstance(v, (str, bytes))):
        v = list(v)
        if n is not None and len(v) != n:
            raise ValueError(f"MSGCNet: expected {n} per-block values, got {len(v)}")
        return v
    return [v] * (1 if n is None else n)
