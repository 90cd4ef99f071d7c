"""Place-recognition model = backbone + aggregator (+ optional PCA-whitening).

Checkpoint contract (fine-tuning LightningModule of the training code):
``ckpt["hyper_parameters"]["model_cfg"] = {"backbone": {...,"_target_": ...},
"aggregator": {..., "_target_": ...}}`` and ``ckpt["state_dict"]`` keys ``model.backbone.*``,
``model.aggregator.*``, ``model.pca.*`` (the module stores ``self.model = PlaceModel(...)``).
"""
from __future__ import annotations

import copy
import functools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from src.utils.errors import DataError

# Checkpoints written before the one-module-per-backbone layout name a single factory and a backbone
# name in model_cfg; they load through this mapping (name -> the backbone's own class).
LEGACY_BACKBONE_FACTORY = "src.models.backbones.build_backbone"
LEGACY_BACKBONE_TARGETS = {
    "vgg16": "src.models.backbones.vgg16.VGG16Backbone",
    "alexnet": "src.models.backbones.alexnet.AlexNetBackbone",
    "mobilenetv3": "src.models.backbones.mobilenetv3.MobileNetV3Backbone",
    "ghostnet": "src.models.backbones.ghostnet.GhostNetBackbone",
    "msgc": "src.models.backbones.msgc.MSGCBackbone",
}


# Hydra's keys besides _target_: a checkpoint's backbone / aggregator config holds a class and its options only
_HYDRA_KEYS = ("_args_", "_partial_", "_recursive_", "_convert_")
_OWN_AGGREGATOR = "src.models.netvlad.NetVLAD"


@functools.lru_cache(maxsize=None)
def _conf_targets(group: str) -> frozenset[str]:
    """The ``_target_`` of each ``conf/<group>/*.yaml`` of this checkout (a new backbone is one module and
    one config); read once per process, not at every checkpoint load."""
    from omegaconf import OmegaConf

    targets = set()
    for f in sorted((Path(__file__).resolve().parents[2] / "conf" / group).glob("*.yaml")):
        try:
            t = OmegaConf.load(f).get("_target_")
        except Exception:  # noqa: BLE001 - an unreadable config names no class
            continue
        if isinstance(t, str):
            targets.add(t)
    return frozenset(targets)


def _nested_target(value: Any, where: str) -> tuple[str, Any] | None:
    """``(key path, target)`` of the first mapping below ``value`` that carries ``_target_``, else None."""
    is_list = isinstance(value, Sequence) and not isinstance(value, (str, bytes))
    items = value.items() if isinstance(value, Mapping) else enumerate(value) if is_list else ()
    for k, v in items:
        here = f"{where}[{k!r}]"
        if isinstance(v, Mapping) and "_target_" in v:
            return here, v["_target_"]
        found = _nested_target(v, here)
        if found is not None:
            return found
    return None


def _check_checkpoint_targets(path: Path, part: str, cfg: Mapping) -> None:
    """A checkpoint's ``model_cfg[part]`` may instantiate only this project's own classes: the backbones of
    conf/backbone/*.yaml and of the old factory (:data:`LEGACY_BACKBONE_TARGETS`), the aggregators of
    conf/aggregator/*.yaml (NetVLAD) -- never a nested ``_target_`` (Hydra would call it with the file's
    arguments) nor Hydra's other keys. Else a one-line DataError naming the file and the target."""
    where = f"hyper_parameters['model_cfg']['{part}']"
    if part == "backbone":
        allowed = _conf_targets("backbone") | set(LEGACY_BACKBONE_TARGETS.values()) | {LEGACY_BACKBONE_FACTORY}
    else:
        allowed = _conf_targets("aggregator") | {_OWN_AGGREGATOR}
    target = cfg.get("_target_")
    if target is not None and (not isinstance(target, str) or target not in allowed):
        raise DataError(path, f"{where}['_target_'] = {target!r} is no {part} class of this project (one of "
                              f"{', '.join(sorted(allowed))}); a checkpoint may build only these (a new {part}: "
                              f"add conf/{part}/<name>.yaml naming its class)")
    special = [k for k in _HYDRA_KEYS if k in cfg]
    if special:
        raise DataError(path, f"{where} has Hydra's {special[0]} key: a checkpoint's {part} config holds its "
                              f"class (_target_) and options only")
    nested = _nested_target({k: v for k, v in cfg.items() if k != "_target_"}, where)
    if nested is not None:
        raise DataError(path, f"{nested[0]} holds a nested _target_ ({nested[1]!r}): a checkpoint may build only "
                              f"its {part} class, not call anything else")


class PlaceModel(nn.Module):
    """Image -> global descriptor.

    Parameters
    ----------
    backbone : nn.Module
        Local feature extractor with ``out_channels``.
    aggregator : nn.Module
        Pooling layer (e.g. :class:`~src.models.netvlad.NetVLAD`) mapping the feature map to a
        ``(B, D)`` L2-normalised descriptor.
    pca : nn.Module, optional
        Applied after the aggregator (e.g. :class:`~src.models.pca.PCAWhitening`).
    input_norm : nn.Module, optional
        Applied to the input images first (e.g. :class:`~src.data.augment.InstanceColourNorm`, per-image
        colour constancy): part of the model, so every reader of a checkpoint (src.evaluate, src.retrieve,
        the localisation observer, export) applies it.
    """

    def __init__(self, backbone: nn.Module, aggregator: nn.Module, pca: nn.Module | None = None,
                 input_norm: nn.Module | None = None) -> None:
        super().__init__()
        self.input_norm = input_norm
        self.backbone = backbone
        self.aggregator = aggregator
        self.pca = pca

    @property
    def descriptor_dim(self) -> int:
        """Output dimension (after PCA when present)."""
        if self.pca is not None:
            return int(self.pca.out_dim)
        return int(getattr(self.aggregator, "output_dim"))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """Local feature map ``(B, C, h, w)`` (after ``input_norm`` when present)."""
        return self.backbone(self.input_norm(x) if self.input_norm is not None else x)

    def feature_extractor(self) -> nn.Module:
        """The module images -> local features (``input_norm`` then the backbone), e.g. for k-means init."""
        return self.backbone if self.input_norm is None else nn.Sequential(self.input_norm, self.backbone)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` ImageNet-normalised images -> ``(B, D)`` unit-norm descriptors."""
        d = self.aggregator(self.features(x))
        if self.pca is not None:
            d = self.pca(d)
        return d


def _to_plain(cfg: Any) -> dict:
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(cfg, DictConfig):
            return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    except ImportError:  # pragma: no cover
        pass
    if not isinstance(cfg, Mapping):
        raise TypeError(f"expected a config mapping, got {type(cfg).__name__}")
    return copy.deepcopy(dict(cfg))


def _instantiate(cfg: dict) -> Any:
    """``hydra.utils.instantiate`` that re-raises the target's own error (one clear line)."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        return instantiate(cfg, _convert_="all")
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, TypeError) and "unexpected keyword" in str(cause):  # e.g. widths= for vgg16
            raise ValueError(f"{cfg['_target_']}: {cause}") from None
        if cause is not None:
            raise cause from None
        raise


# The weight options of the project's backbones (src.models.backbones.base): optional for a new backbone class
WEIGHT_OPTIONS = ("pretrained", "weights", "init_from")


def _accepted_options(target: Any) -> set[str] | None:
    """The keyword parameters that the class ``target`` (a dotted name) names in its constructor, or None
    when unknown (not importable here: the build then names the problem)."""
    import inspect

    from hydra.utils import get_class

    if not isinstance(target, str):
        return None
    try:
        params = inspect.signature(get_class(target)).parameters.values()
    except Exception:  # noqa: BLE001 - not importable / no signature
        return None
    return {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def without_weights(backbone_cfg: Mapping, pretrained: bool = False) -> dict:
    """A copy of ``backbone_cfg`` that builds the backbone without loading weights: ``pretrained`` (False,
    or the value given), ``weights=None`` and ``init_from=None`` -- each set only when the config has the key
    or the class names that parameter. :mod:`src.models.backbones.base` makes these options optional for a
    backbone class (its contract is ``out_channels``, ``layers()``, ``stages``): a class without them is built
    with its own options only, not refused for an unexpected keyword."""
    cfg = _to_plain(backbone_cfg)
    target = cfg.get("_target_")
    if target == LEGACY_BACKBONE_FACTORY:  # the old factory takes them all
        accepted: set[str] | None = set(WEIGHT_OPTIONS)
    else:
        accepted = _accepted_options(target)
    values = {"pretrained": bool(pretrained), "weights": None, "init_from": None}
    for key in WEIGHT_OPTIONS:
        if key in cfg or (accepted is not None and key in accepted):
            cfg[key] = values[key]
    return cfg


def build_place_model(backbone_cfg: Mapping, aggregator_cfg: Mapping, pca_dim: int | None = None,
                      input_norm: Mapping | None = None) -> PlaceModel:
    """Instantiate backbone and aggregator from ``_target_`` configs.

    ``input_norm``: options of :class:`~src.data.augment.InstanceColourNorm` (``{}`` = its defaults) for a
    per-image colour normalisation carried by the model; None = none.

    A backbone config of the old single factory (``_target_: src.models.backbones.build_backbone``,
    ``name: msgc``; checkpoints written before) is mapped to that backbone's own class.

    The aggregator's ``dim`` is filled from ``backbone.out_channels`` when null/absent (an
    explicit, different value is an error). With ``pca_dim`` an (unfitted)
    :class:`~src.models.pca.PCAWhitening` of that output size is attached.
    """
    from src.models.pca import PCAWhitening

    bcfg, acfg = _to_plain(backbone_cfg), _to_plain(aggregator_cfg)
    for what, c in (("backbone", bcfg), ("aggregator", acfg)):
        if "_target_" not in c:
            raise ValueError(f"{what} config has no _target_: {sorted(c)}")
    if bcfg["_target_"] == LEGACY_BACKBONE_FACTORY:
        if bcfg.get("name") not in LEGACY_BACKBONE_TARGETS:
            raise ValueError(f"backbone name={bcfg.get('name')!r} of a {LEGACY_BACKBONE_FACTORY} config is none of "
                             f"{', '.join(LEGACY_BACKBONE_TARGETS)}")
        bcfg["_target_"] = LEGACY_BACKBONE_TARGETS[bcfg["name"]]
    backbone = _instantiate(bcfg)
    dim = int(backbone.out_channels)
    if acfg.get("dim") is None:
        acfg["dim"] = dim
    elif int(acfg["dim"]) != dim:
        raise ValueError(f"aggregator dim={acfg['dim']} does not match backbone out_channels={dim}; "
                         f"leave aggregator.dim null")
    aggregator = _instantiate(acfg)
    pca = PCAWhitening(int(aggregator.output_dim), int(pca_dim)) if pca_dim else None
    norm = None
    if input_norm is not None:
        from src.data.augment import InstanceColourNorm

        try:
            norm = InstanceColourNorm(**_to_plain(input_norm))
        except TypeError as exc:  # an unknown key
            raise ValueError(f"input_norm: {exc}") from None
    return PlaceModel(backbone, aggregator, pca, input_norm=norm)


def _check_map_location(map_location: Any) -> torch.device | None:
    """``map_location`` as the device the model goes to (None for a dict / callable, which go to
    ``torch.load`` as they are), or a one-line DataError when it names no device of this machine
    (``map_location=cuda: no CUDA device on this machine``) -- checked before the checkpoint is read, so a
    valid checkpoint is never reported as unreadable for it."""
    if map_location is None or isinstance(map_location, Mapping) or callable(map_location):
        return None
    try:
        dev = torch.device(map_location)
    except (RuntimeError, TypeError, ValueError):
        raise DataError(None, f"map_location={map_location!r}: not a device (cpu, cuda, cuda:0, mps, ...)") from None
    if dev.type == "cpu" or dev.type == "meta":
        return dev
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise DataError(None, f"map_location={map_location}: no CUDA device on this machine")
        if dev.index is not None and dev.index >= n:
            raise DataError(None, f"map_location={map_location}: this machine has {n} CUDA device(s) "
                                  f"(cuda:0{f' .. cuda:{n - 1}' if n > 1 else ''})")
        return dev
    if dev.type == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise DataError(None, f"map_location={map_location}: no MPS device on this machine")
        return dev
    backend = getattr(torch, dev.type, None)  # xpu, ... (torch.<type>.is_available())
    available = getattr(backend, "is_available", None)
    if callable(available) and not available():
        raise DataError(None, f"map_location={map_location}: no {dev.type.upper()} device on this machine")
    return dev


def load_place_model(ckpt_path: str | Path, map_location: str | torch.device = "cpu",
                     loaded: Mapping | None = None) -> PlaceModel:
    """Rebuild the fine-tuned model of a Lightning checkpoint and load its weights (eval mode).

    The backbone is rebuilt with ``pretrained=False, weights=None, init_from=None`` (the
    checkpoint holds all weights): each of these set only where the checkpoint's backbone config has
    the key or its class takes it (:func:`without_weights`; a backbone class without weight options is
    rebuilt with its own options). A ``model.pca.*`` block in the state dict attaches a
    PCA-whitening layer of the stored size. ``loaded``: the checkpoint's dict when the caller has
    already read ``ckpt_path`` (e.g. to validate it), so the file is read once. ``map_location``: a
    device (``"cpu"``, ``"cuda:0"``, ``torch.device``) the returned model lives on -- checked first, a
    device this machine lacks is a one-line DataError --, or a dict / callable passed to ``torch.load``.

    Trust: the file is read with :func:`src.utils.validate.load_checkpoint` (``weights_only=True`` with the
    types of this project's own checkpoints; any other pickled object is a one-line DataError unless
    ``PDR_VPR_TRUST_CHECKPOINTS=1``), and ``model_cfg`` may name only this project's own backbone and
    aggregator classes (conf/backbone/*.yaml, :data:`LEGACY_BACKBONE_TARGETS`, conf/aggregator/*.yaml), with
    no nested ``_target_`` -- always, the variable does not lift this.
    """
    from src.utils.validate import load_checkpoint, torch_error_line

    device = _check_map_location(map_location)
    path = Path(ckpt_path)
    if loaded is not None:
        ckpt = loaded
    elif not path.is_file():
        raise DataError(path, "checkpoint not found")
    else:
        try:  # weights_only=True with this project's own types (else refused, unless PDR_VPR_TRUST_CHECKPOINTS=1)
            ckpt = load_checkpoint(path, map_location="cpu" if device is not None else map_location)
        except DataError:  # a pickled type it refuses: its own line
            raise
        except Exception as exc:  # noqa: BLE001
            raise DataError(path, f"cannot be read as a torch checkpoint ({type(exc).__name__}: "
                                  f"{torch_error_line(exc)})") from None
    if not isinstance(ckpt, Mapping) or "state_dict" not in ckpt:
        raise DataError(path, "not a Lightning checkpoint", "dict with 'state_dict' and 'hyper_parameters'")
    hp = ckpt.get("hyper_parameters") or {}
    model_cfg = hp.get("model_cfg") if isinstance(hp, Mapping) else None
    if not isinstance(model_cfg, Mapping) or "backbone" not in model_cfg or "aggregator" not in model_cfg:
        raise DataError(path, "hyper_parameters lack model_cfg",
                        "hyper_parameters['model_cfg'] = {'backbone': {...}, 'aggregator': {...}}")
    for part in ("backbone", "aggregator"):
        if not isinstance(model_cfg[part], Mapping):
            raise DataError(path, f"hyper_parameters['model_cfg']['{part}'] is "
                                  f"{'null' if model_cfg[part] is None else 'a ' + type(model_cfg[part]).__name__}",
                            f"a {part} config with _target_")
    norm_cfg = model_cfg.get("input_norm")
    if norm_cfg is not None and not isinstance(norm_cfg, Mapping):
        raise DataError(path, f"hyper_parameters['model_cfg']['input_norm'] is a {type(norm_cfg).__name__}",
                        "null or a mapping of InstanceColourNorm options")
    sd = {k[len("model."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    if not sd:
        raise DataError(path, "state_dict has no 'model.*' keys (not a fine-tuning checkpoint?)")
    bcfg, acfg = _to_plain(model_cfg["backbone"]), _to_plain(model_cfg["aggregator"])
    _check_checkpoint_targets(path, "backbone", bcfg)
    _check_checkpoint_targets(path, "aggregator", acfg)
    bcfg = without_weights(bcfg)  # only the weight options the config has / the class takes (base.py)
    pca_dim = int(sd["pca.proj"].shape[0]) if "pca.proj" in sd else None
    try:
        model = build_place_model(bcfg, acfg, pca_dim=pca_dim, input_norm=norm_cfg)
        # fused MSGC kernels (inference-only) are derived, not stored
        sd = {k: v for k, v in sd.items() if ".fused." not in k}
        model.load_state_dict(sd, strict=True)
    except (RuntimeError, ValueError, TypeError) as exc:
        raise DataError(path, f"weights do not fit model_cfg ({str(exc).splitlines()[0]})") from exc
    if device is not None:
        model = model.to(device)
    return model.eval()
