"""GhostNet (timm ``ghostnet_100``) stem + blocks up to the 960-channel stage: D = 960, stride 32."""
from __future__ import annotations

import torch.nn as nn

from src.models.backbones.base import Backbone, check_online, pretrained_error


class GhostNetBackbone(Backbone):
    """timm GhostNet without pooling/head: ``conv_stem, bn1, act1, blocks`` (stages ``stage0..``).

    ``name`` is the config's label and builds nothing; the other arguments: see :mod:`.base`.
    ``pretrained=True`` downloads the timm weights from the Hugging Face hub.
    """

    def __init__(self, name: str = "ghostnet", pretrained: bool = False, weights: str | None = None,
                 init_from: str | None = None, trainable_from: int | str | None = None) -> None:
        import timm

        super().__init__()
        if pretrained:
            check_online("huggingface.co", "ghostnet")
            try:
                model = timm.create_model("ghostnet_100", pretrained=True)
            except Exception as exc:  # noqa: BLE001 - re-raised as one clear line
                raise pretrained_error("ghostnet", exc) from exc
        else:
            model = timm.create_model("ghostnet_100", pretrained=False)
        self.conv_stem, self.bn1, self.act1, self.blocks = model.conv_stem, model.bn1, model.act1, model.blocks
        convs = [m for m in self.blocks[-1].modules() if isinstance(m, nn.Conv2d)]
        self.out_channels = int(convs[-1].out_channels)
        self.stages = {f"stage{i}": 3 + i for i in range(len(self.blocks))}
        self.finish(weights, init_from, trainable_from)

    def layers(self) -> list[tuple[str, nn.Module]]:
        head = [("conv_stem", self.conv_stem), ("bn1", self.bn1), ("act1", self.act1)]
        return head + [(f"blocks.{n}", m) for n, m in self.blocks.named_children()]
