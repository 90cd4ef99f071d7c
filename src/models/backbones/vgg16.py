"""VGG16 (torchvision) cropped at conv5_3, before its ReLU: D = 512, stride 16 (the NetVLAD paper's network)."""
from __future__ import annotations

import torchvision.models as tvm

from src.models.backbones.base import TorchvisionFeatures


class VGG16Backbone(TorchvisionFeatures):
    """``features[:29]`` of torchvision's VGG16; stages ``conv1`` .. ``conv5`` for ``trainable_from``."""

    source = staticmethod(tvm.vgg16)
    weights_name = "VGG16_Weights.IMAGENET1K_V1"
    crop, dim = 29, 512
    stages = {"conv1": 0, "conv2": 5, "conv3": 10, "conv4": 17, "conv5": 24}
