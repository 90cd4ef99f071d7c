"""The shared part of every backbone: the :class:`Backbone` base class (ordered layers, freezing,
``out_channels``), weight loading and the ImageNet-weights download guard.

A backbone maps ``(B, 3, H, W)`` ImageNet-normalised images to a ``(B, D, h, w)`` feature map and
exposes ``out_channels = D``. Each one lives in its own module of this package and is built from
its own YAML in ``conf/backbone/`` (``_target_: src.models.backbones.<file>.<Class>``); adding a
backbone is one module and one YAML. ``name`` in the YAML is a label (logs, checkpoint checks).

Sub-module names follow the source model (``features.N`` for torchvision, ``conv_stem``/
``bn1``/``blocks.N`` for timm), so a state dict of the full, uncropped torchvision/timm model
loads directly into the cropped part.

Weights, applied in this order by :meth:`Backbone.finish`, which every constructor ends with:

* ``pretrained=True``: torchvision / timm ImageNet weights (needs internet; a clear
  :class:`PretrainedWeightsError` otherwise), loaded by the backbone's constructor;
* ``weights=PATH``: a local state dict (of the full source model or of the cropped backbone);
* ``init_from=CKPT``: this project's own checkpoint (Places365 pretraining: keys
  ``backbone.*`` plus an ignored ``head.*``; fine-tuning: ``model.backbone.*``; or a plain
  state dict).

``trainable_from`` freezes everything before a layer (a stage name such as ``"conv5"``, a
layer name such as ``"blocks.3"`` or an integer index into :meth:`Backbone.layer_names`).
Frozen layers keep BatchNorm statistics fixed (they stay in eval mode under ``.train()``).
"""
from __future__ import annotations

import os
import socket
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from src.utils.errors import DataError


class PretrainedWeightsError(RuntimeError):
    """ImageNet weights could not be obtained (no internet, no cache)."""


class Backbone(nn.Module):
    """Base class: an ordered list of top-level layers, freezing, ``out_channels``.

    Subclasses set ``self.out_channels`` and implement :meth:`layers` (ordered
    ``(name, module)`` pairs whose composition is the forward pass) and ``stages`` (stage name
    -> index into the layer list).
    """

    out_channels: int
    stages: dict[str, int] = {}

    def __init__(self) -> None:
        super().__init__()
        self._frozen_upto = 0  # layers [0, _frozen_upto) are frozen

    def finish(self, weights: str | None, init_from: str | None, trainable_from: int | str | None) -> None:
        """Load ``weights=PATH``, then ``init_from=CKPT``, then freeze (the end of every constructor)."""
        if weights:
            load_weights(self, weights)
        if init_from:
            load_init_checkpoint(self, init_from)
        self.freeze(trainable_from)

    def layers(self) -> list[tuple[str, nn.Module]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def layer_names(self) -> list[str]:
        """Names of the top-level layers, in forward order."""
        return [n for n, _ in self.layers()]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for _, layer in self.layers():
            x = layer(x)
        return x

    def freeze(self, trainable_from: int | str | None) -> None:
        """Freeze all layers before ``trainable_from`` (None or 0: everything trainable).

        ``trainable_from`` is an index into :meth:`layer_names`, a layer name, or a stage name
        from ``self.stages`` (e.g. ``"conv5"`` for VGG16/AlexNet). ``"none"``/``"frozen"``
        freezes the whole backbone.
        """
        idx = self.resolve_layer_index(trainable_from)
        layers = self.layers()
        for i, (_, layer) in enumerate(layers):
            for p in layer.parameters():
                p.requires_grad_(i >= idx)
        self._frozen_upto = idx
        self.train(self.training)

    def resolve_layer_index(self, trainable_from: int | str | None) -> int:
        """Index of the first trainable layer for a ``trainable_from`` spec."""
        names = self.layer_names()
        if trainable_from is None:
            return 0
        if isinstance(trainable_from, str):
            key = trainable_from.strip()
            if key.lower() in ("none", "frozen"):
                return len(names)
            if key.lower() in ("all", ""):
                return 0
            if key in self.stages:
                return self.stages[key]
            if key in names:
                return names.index(key)
            if key.lstrip("-").isdigit():
                trainable_from = int(key)
            else:
                raise ValueError(f"{type(self).__name__}: unknown trainable_from={trainable_from!r}; "
                                 f"use a stage {sorted(self.stages)}, a layer name {names[:3]}... or an index")
        idx = int(trainable_from)
        if idx < 0:
            idx += len(names)
        if not 0 <= idx <= len(names):
            raise ValueError(f"{type(self).__name__}: trainable_from={trainable_from} out of range "
                             f"[0, {len(names)}]")
        return idx

    def train(self, mode: bool = True) -> "Backbone":
        super().train(mode)
        if mode and self._frozen_upto:
            for _, layer in self.layers()[: self._frozen_upto]:
                layer.eval()
        return self


class TorchvisionFeatures(Backbone):
    """A prefix of a torchvision model's ``features`` Sequential (keys ``features.N.*``).

    A subclass names its source: ``source`` (the torchvision constructor), ``weights_name`` (its
    ImageNet weights enum member, e.g. ``"VGG16_Weights.IMAGENET1K_V1"``), ``crop`` (the number of
    ``features`` layers kept; None keeps all), ``dim`` (their output channels) and ``stages``.
    ``name`` is the config's label and builds nothing; the other arguments: see the module docstring.
    """

    source: Callable[..., nn.Module]
    weights_name: str
    crop: int | None = None
    dim: int

    def __init__(self, name: str | None = None, pretrained: bool = False, weights: str | None = None,
                 init_from: str | None = None, trainable_from: int | str | None = None) -> None:
        super().__init__()
        model = self._source_model(pretrained, name or type(self).__name__)
        self.features = model.features if self.crop is None else model.features[: self.crop]
        self.out_channels = int(self.dim)
        self.stages = dict(type(self).stages)
        self.finish(weights, init_from, trainable_from)

    def layers(self) -> list[tuple[str, nn.Module]]:
        return [(f"features.{n}", m) for n, m in self.features.named_children()]

    def _source_model(self, pretrained: bool, key: str) -> nn.Module:
        """The full torchvision model, with its ImageNet weights when ``pretrained``."""
        ctor = type(self).source
        if not pretrained:
            return ctor(weights=None)
        import torchvision.models as tvm

        enum, member = self.weights_name.split(".")
        try:
            return ctor(weights=getattr(getattr(tvm, enum), member))
        except Exception as exc:  # noqa: BLE001 - re-raised as one clear line
            raise pretrained_error(key, exc) from exc


def check_online(host: str, key: str, timeout: float = 3.0) -> None:
    """Fail fast (instead of the hub's ~45 s of retries) when ``host`` is unreachable.

    With a warm local cache and no network, set ``HF_HUB_OFFLINE=1``: the check is skipped and
    the hub client reads the cache.
    """
    if any(os.environ.get(v) for v in ("HTTPS_PROXY", "https_proxy", "ALL_PROXY", "all_proxy")):
        return  # a proxy decides; let the hub client try
    if os.environ.get("HF_HUB_OFFLINE", "0") not in ("", "0", "false", "False"):
        return  # offline mode: only the local cache is consulted, which fails fast by itself
    try:
        with socket.create_connection((host, 443), timeout=timeout):
            pass
    except OSError as exc:
        raise pretrained_error(key, exc) from exc


def pretrained_error(key: str, exc: BaseException) -> PretrainedWeightsError:
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return PretrainedWeightsError(
        f"could not download the ImageNet weights of backbone {key!r} ({type(exc).__name__}: {msg}); "
        f"without internet pass backbone.pretrained=false backbone.weights=PATH (a local state dict)")


# --------------------------------------------------------------------------------------------
# state-dict loading

def _torch_load(path: str | Path) -> Any:
    """The file of ``backbone.weights`` / ``init_from`` under :func:`src.utils.validate.load_checkpoint`'s rule:
    ``weights_only=True`` with the types of this project's own checkpoints; a file with any other pickled
    object is a one-line DataError, loaded with ``weights_only=False`` only when the user opts in with
    ``PDR_VPR_TRUST_CHECKPOINTS=1`` (unpickling can run code)."""
    from src.utils.validate import load_checkpoint

    path = Path(path)
    if not path.is_file():
        raise DataError(path, "file not found")
    try:
        return load_checkpoint(path, map_location="cpu")
    except DataError:  # a pickled type the weights-only load refuses: its own line
        raise
    except Exception as exc:  # noqa: BLE001
        raise DataError(path, f"cannot be read as a torch checkpoint ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''})") from exc


def _as_state_dict(obj: Any, path: str | Path) -> dict[str, torch.Tensor]:
    if isinstance(obj, nn.Module):
        obj = obj.state_dict()
    if isinstance(obj, Mapping):
        for k in ("state_dict", "model_state_dict", "model"):
            if k in obj and isinstance(obj[k], Mapping):
                obj = obj[k]
                break
    if not isinstance(obj, Mapping) or not obj or not all(torch.is_tensor(v) for v in obj.values()):
        raise DataError(path, "is not a state dict of tensors")
    return dict(obj)


def _load_matching(module: nn.Module, sd: Mapping[str, torch.Tensor], path: str | Path, what: str) -> None:
    """Load ``sd`` into ``module``; every key of the module must be present with its shape."""
    own = module.state_dict()
    missing = [k for k in own if k not in sd]
    bad = [k for k in own if k in sd and tuple(sd[k].shape) != tuple(own[k].shape)]
    if len(missing) == len(own):
        raise DataError(path, f"no {what} keys match the backbone (e.g. expected {next(iter(own))!r}, "
                              f"file has {next(iter(sd))!r})")
    if missing or bad:
        detail = (f"{len(missing)} missing (e.g. {missing[0]!r})" if missing else "") + \
                 ("; " if missing and bad else "") + \
                 (f"{len(bad)} with another shape (e.g. {bad[0]!r}: {tuple(sd[bad[0]].shape)} vs "
                  f"{tuple(own[bad[0]].shape)})" if bad else "")
        raise DataError(path, f"{what} weights do not fit the backbone: {detail}")
    module.load_state_dict({k: sd[k] for k in own}, strict=True)


def load_weights(backbone: Backbone, path: str | Path) -> None:
    """Load a local state dict of the full source model or of the cropped backbone.

    Keys may carry a ``module.``/``backbone.``/``model.backbone.`` prefix; extra keys (the
    classifier of a full torchvision/timm model) are ignored.
    """
    sd = _as_state_dict(_torch_load(path), path)
    own = backbone.state_dict()
    best, best_hits = sd, -1
    for prefix in ("", "module.", "backbone.", "model.backbone.", "model."):
        cand = {k[len(prefix):]: v for k, v in sd.items() if k.startswith(prefix)}
        hits = sum(k in cand for k in own)
        if hits > best_hits:
            best, best_hits = cand, hits
    _load_matching(backbone, best, path, "weights-file")


def load_init_checkpoint(backbone: Backbone, path: str | Path) -> None:
    """Load the backbone part of this project's checkpoint.

    Accepted: a Lightning ``.ckpt`` of the Places365 pretraining module (``state_dict`` keys
    ``backbone.*``; ``head.*`` ignored), of the fine-tuning module (``model.backbone.*``;
    ``model.aggregator.*``/``model.pca.*`` ignored), or a plain state dict (with or without a
    ``backbone.`` prefix).
    """
    sd = _as_state_dict(_torch_load(path), path)
    for prefix in ("model.backbone.", "backbone."):
        if any(k.startswith(prefix) for k in sd):
            sd = {k[len(prefix):]: v for k, v in sd.items() if k.startswith(prefix)}
            break
    _load_matching(backbone, sd, path, "init_from backbone")
