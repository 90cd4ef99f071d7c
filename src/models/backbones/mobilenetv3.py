"""MobileNetV3-Large (torchvision) ``features`` up to the 960-channel last stage: D = 960, stride 32."""
from __future__ import annotations

import torchvision.models as tvm

from src.models.backbones.base import TorchvisionFeatures


class MobileNetV3Backbone(TorchvisionFeatures):
    """All of torchvision's MobileNetV3-Large ``features``; stages ``stage0`` .. ``stage16``."""

    source = staticmethod(tvm.mobilenet_v3_large)
    weights_name = "MobileNet_V3_Large_Weights.IMAGENET1K_V1"
    crop, dim = None, 960
    stages = {f"stage{i}": i for i in range(17)}
