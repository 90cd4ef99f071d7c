"""MobileNetV3-Large (torchvision) ``features`` up to the 960-channel last stage: D = 960, stride 32."""
from __future__ import annotations

import torchvision.models as tvm

from src.models.backbones.base import TorchvisionFeatures


class MobileNetV3Backbone(TorchvisionFeatures):
    """All of torchvision's MobileNetV3-Large ``features``; stages ``stage0`` .. ``stage16``.

    ``name`` is the config's label and builds nothing; the other arguments: see :mod:`.base`.
    """

    def __init__(self, name: str = "mobilenetv3", pretrained: bool = False, weights: str | None = None,
                 init_from: str | None = None, trainable_from: int | str | None = None) -> None:
        model = self.source_model(tvm.mobilenet_v3_large, tvm.MobileNet_V3_Large_Weights.IMAGENET1K_V1,
                                  pretrained, "mobilenetv3")
        super().__init__(model.features, 960, {f"stage{i}": i for i in range(17)})
        self.finish(weights, init_from, trainable_from)
