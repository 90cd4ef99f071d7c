"""AlexNet (torchvision) cropped at conv5, before its ReLU: D = 256."""
from __future__ import annotations

import torchvision.models as tvm

from src.models.backbones.base import TorchvisionFeatures


class AlexNetBackbone(TorchvisionFeatures):
    """``features[:11]`` of torchvision's AlexNet; stages ``conv1`` .. ``conv5`` for ``trainable_from``."""

    source = staticmethod(tvm.alexnet)
    weights_name = "AlexNet_Weights.IMAGENET1K_V1"
    crop, dim = 11, 256
    stages = {"conv1": 0, "conv2": 3, "conv3": 6, "conv4": 8, "conv5": 10}
