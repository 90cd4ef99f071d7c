"""VGG16 (torchvision) cropped at conv5_3, before its ReLU: D = 512, stride 16 (the NetVLAD paper's network)."""
from __future__ import annotations

import torchvision.models as tvm

from src.models.backbones.base import TorchvisionFeatures


class VGG16Backbone(TorchvisionFeatures):
    """``features[:29]`` of torchvision's VGG16; stages ``conv1`` .. ``conv5`` for ``trainable_from``.

    ``name`` is the config's label and builds nothing; the other arguments: see :mod:`.base`.
    """

    def __init__(self, name: str = "vgg16", pretrained: bool = False, weights: str | None = None,
                 init_from: str | None = None, trainable_from: int | str | None = None) -> None:
        model = self.source_model(tvm.vgg16, tvm.VGG16_Weights.IMAGENET1K_V1, pretrained, "vgg16")
        super().__init__(model.features[:29], 512, {"conv1": 0, "conv2": 5, "conv3": 10, "conv4": 17, "conv5": 24})
        self.finish(weights, init_from, trainable_from)
