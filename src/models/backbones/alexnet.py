"""AlexNet (torchvision) cropped at conv5, before its ReLU: D = 256."""
from __future__ import annotations

import torchvision.models as tvm

from src.models.backbones.base import TorchvisionFeatures


class AlexNetBackbone(TorchvisionFeatures):
    """``features[:11]`` of torchvision's AlexNet; stages ``conv1`` .. ``conv5`` for ``trainable_from``.

    ``name`` is the config's label and builds nothing; the other arguments: see :mod:`.base`.
    """

    def __init__(self, name: str = "alexnet", pretrained: bool = False, weights: str | None = None,
                 init_from: str | None = None, trainable_from: int | str | None = None) -> None:
        model = self.source_model(tvm.alexnet, tvm.AlexNet_Weights.IMAGENET1K_V1, pretrained, "alexnet")
        super().__init__(model.features[:11], 256, {"conv1": 0, "conv2": 3, "conv3": 6, "conv4": 8, "conv5": 10})
        self.finish(weights, init_from, trainable_from)
