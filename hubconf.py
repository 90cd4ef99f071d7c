"""torch.hub entry points for the five place-recognition models of this project.

    model = torch.hub.load("<owner>/pdr-vpr", "msgc_netvlad", ckpt="path/or/url.ckpt")
    model = torch.hub.load("/path/to/pdr-vpr", "vgg16_netvlad", source="local", ckpt="best.ckpt")

Each entry point returns a :class:`src.models.place_model.PlaceModel` in eval mode: ``(B, 3, H, W)``
ImageNet-normalised images -> ``(B, K*D)`` L2-normalised NetVLAD descriptors. ``ckpt`` is a
checkpoint written by ``python -m src.train`` (a local path or an http(s) URL, downloaded once to
the torch hub cache as ``<name>-<hash of the URL>.<ext>``); its backbone must be the entry point's.
Without ``ckpt`` the network is built from ``conf/backbone/<name>.yaml`` and
``conf/aggregator/netvlad.yaml`` with random weights (``pretrained=True``: torchvision/timm
ImageNet weights for the four reference backbones).
"""
from __future__ import annotations

from pathlib import Path

dependencies = ["torch", "torchvision", "timm", "omegaconf", "hydra"]

_ROOT = Path(__file__).resolve().parent
_ENTRY_BACKBONES = ("msgc", "vgg16", "alexnet", "mobilenetv3", "ghostnet")  # <name>_netvlad entry points


def _url_cache_name(url: str) -> str:
    """Cache file name for ``url``: its readable file name plus a hash of the whole URL.

    Two URLs that end in the same name (``.../run1/best.ckpt``, ``.../run2/best.ckpt``) get two
    cache entries, so neither load returns the other's weights.
    """
    import hashlib
    import re

    name = url.split("?")[0].split("#")[0].rstrip("/").rsplit("/", 1)[-1]
    name = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip(".") or "model.ckpt"
    stem, dot, suffix = name.rpartition(".")
    if not dot or not stem:
        stem, suffix = name, "ckpt"
    return f"{stem}-{hashlib.sha256(url.encode()).hexdigest()[:16]}.{suffix}"


def _resolve_ckpt(ckpt: str) -> Path:
    if str(ckpt).startswith(("http://", "https://")):
        import torch

        from src.utils.errors import DataError

        dest = Path(torch.hub.get_dir()) / "checkpoints" / "pdr_vpr" / _url_cache_name(str(ckpt))
        if not dest.is_file():
            dest.parent.mkdir(parents=True, exist_ok=True)
            try:  # downloads to a temporary file next to dest, renamed onto it when complete
                torch.hub.download_url_to_file(str(ckpt), str(dest), progress=True)
            except OSError as exc:  # URLError / HTTPError are OSErrors
                raise DataError(ckpt, f"checkpoint cannot be downloaded ({exc})") from exc
        return dest
    return Path(ckpt)


def _load(name: str, ckpt: str | None, pretrained: bool, map_location):
    from omegaconf import OmegaConf

    from src.models.place_model import build_place_model, load_place_model
    from src.utils.errors import DataError

    bcfg = OmegaConf.to_container(OmegaConf.load(_ROOT / "conf" / "backbone" / f"{name}.yaml"), resolve=True)
    if ckpt is not None:
        path = _resolve_ckpt(ckpt)
        model = load_place_model(path, map_location=map_location)
        cls = type(model.backbone)
        target = f"{cls.__module__}.{cls.__qualname__}"
        if target != bcfg["_target_"]:
            got = _ckpt_backbone(path, target)
            if got in _ENTRY_BACKBONES:
                raise DataError(path, f"holds a {got} model, not {name} (use the {got}_netvlad entry point)")
            raise DataError(path, f"holds a {got} model, not {name} (no entry point of this hubconf builds it)")
        return model.eval()
    acfg = OmegaConf.to_container(OmegaConf.load(_ROOT / "conf" / "aggregator" / "netvlad.yaml"), resolve=True)
    bcfg.update(pretrained=bool(pretrained), weights=None, init_from=None)
    return build_place_model(bcfg, acfg).eval()


def _ckpt_backbone(path: Path, target: str) -> str:
    """The checkpoint's backbone as an entry-point name: its optional ``name`` label, else the
    conf/backbone/<name>.yaml whose ``_target_`` is the loaded backbone class ``target``, else ``target``."""
    import torch
    from omegaconf import OmegaConf

    ckpt = torch.load(path, map_location="cpu", weights_only=False)  # load_place_model has vetted it
    backbone = ckpt["hyper_parameters"]["model_cfg"]["backbone"]
    label = backbone.get("name") if hasattr(backbone, "get") else None
    if label:
        return str(label)
    for name in _ENTRY_BACKBONES:
        if OmegaConf.load(_ROOT / "conf" / "backbone" / f"{name}.yaml").get("_target_") == target:
            return name
    return target


def msgc_netvlad(ckpt: str | None = None, pretrained: bool = False, map_location="cpu"):
    """MSGC-NetVLAD (this paper): 1.11 M parameters, ~181 M MACs at 224x224."""
    return _load("msgc", ckpt, pretrained, map_location)


def vgg16_netvlad(ckpt: str | None = None, pretrained: bool = False, map_location="cpu"):
    """VGG16 cropped at conv5_3 + NetVLAD (the NetVLAD paper's network)."""
    return _load("vgg16", ckpt, pretrained, map_location)


def alexnet_netvlad(ckpt: str | None = None, pretrained: bool = False, map_location="cpu"):
    """AlexNet cropped at conv5 + NetVLAD."""
    return _load("alexnet", ckpt, pretrained, map_location)


def mobilenetv3_netvlad(ckpt: str | None = None, pretrained: bool = False, map_location="cpu"):
    """MobileNetV3-Large features + NetVLAD."""
    return _load("mobilenetv3", ckpt, pretrained, map_location)


def ghostnet_netvlad(ckpt: str | None = None, pretrained: bool = False, map_location="cpu"):
    """GhostNet (timm ghostnet_100) features + NetVLAD."""
    return _load("ghostnet", ckpt, pretrained, map_location)
