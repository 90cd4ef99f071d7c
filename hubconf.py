"""torch.hub entry points for the place-recognition models of this project.

    model = torch.hub.load("<owner>/pdr-vpr", "msgc_netvlad", ckpt="path/or/url.ckpt")
    model = torch.hub.load("/path/to/pdr-vpr", "vgg16_netvlad", source="local", ckpt="best.ckpt")
    model = torch.hub.load("/path/to/pdr-vpr", "place_model", source="local", ckpt="best.ckpt")  # any model

Each entry point returns a :class:`src.models.place_model.PlaceModel` in eval mode: ``(B, 3, H, W)``
ImageNet-normalised images -> ``(B, D)`` L2-normalised descriptors. ``ckpt`` is a checkpoint written by
``python -m src.train`` (a local path or an http(s) URL, downloaded once to the torch hub cache as
``<name>-<hash of the URL>.<ext>``; a download that is no readable checkpoint is not cached).
``map_location`` (default ``"cpu"``): the device the returned model lives on (a device this machine lacks
is a one-line error).

* ``<name>_netvlad`` (``msgc``, ``vgg16``, ``alexnet``, ``mobilenetv3``, ``ghostnet``): the paper's five
  NetVLAD models, ``(B, K*D)`` NetVLAD descriptors. A checkpoint's backbone must be the entry point's and its
  aggregator NetVLAD (another, e.g. GeM, is a one-line error naming it: load it with ``place_model``).
  Without ``ckpt`` the network is built from ``conf/backbone/<name>.yaml`` and
  ``conf/aggregator/netvlad.yaml`` with random weights (``pretrained=True``: torchvision/timm ImageNet
  weights for the four reference backbones).
* ``place_model(ckpt=...)``: whatever model the checkpoint holds -- any backbone of ``conf/backbone/`` (a
  new one is one module and one YAML, no entry point to add here) with any aggregator of
  ``conf/aggregator/`` (``D`` is then the aggregator's ``output_dim``, e.g. ``K*D`` for NetVLAD, ``D`` for
  GeM). ``ckpt`` is required.

A checkpoint (local or downloaded) is read with ``weights_only=True``, allowing only the types of this
project's own checkpoints, and may build only this project's backbone / aggregator classes; a file with
any other pickled object is a one-line error, loaded anyway only when the user opts in with the
environment variable ``PDR_VPR_TRUST_CHECKPOINTS=1`` (for a file you trust: unpickling can run code).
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


def _is_url(ckpt: str) -> bool:
    return str(ckpt).startswith(("http://", "https://"))


def _resolve_ckpt(ckpt: str) -> tuple[Path, dict | None]:
    """``ckpt`` as a local path, and the checkpoint's dict (on the CPU) when this call read it: a URL is
    downloaded once into the torch hub cache. A download that is no readable checkpoint (an HTML error page
    served with status 200, a cut-off file), or one holding a pickled type the weights-only load refuses,
    is deleted, not cached, so a later load downloads again instead of failing on the cached junk for good."""
    if not _is_url(ckpt):
        return Path(ckpt), None
    import os
    import tempfile

    import torch

    from src.utils.errors import DataError
    from src.utils.validate import CheckpointRefused, checkpoint_info

    dest = Path(torch.hub.get_dir()) / "checkpoints" / "pdr_vpr" / _url_cache_name(str(ckpt))
    if dest.is_file():
        return dest, None
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=dest.suffix, dir=dest.parent)
    os.close(fd)
    try:
        try:  # torch downloads to a .partial file next to tmp, renamed onto it when complete
            torch.hub.download_url_to_file(str(ckpt), tmp, progress=True)
        except OSError as exc:  # URLError / HTTPError are OSErrors
            raise DataError(ckpt, f"checkpoint cannot be downloaded ({exc})") from exc
        try:
            loaded = checkpoint_info(tmp, key="ckpt")["ckpt"]
        except CheckpointRefused as exc:  # a pickled type: never loaded unsafely unless the user opted in
            raise CheckpointRefused(ckpt, f"the download is not cached: {exc.problem.removeprefix('ckpt: ')}") \
                from None
        except DataError as exc:
            problem = str(exc.problem or exc).removeprefix("ckpt: ")
            raise DataError(ckpt, f"the downloaded file is {problem}; it was not cached (a server error page? "
                                  "check the URL, or try again later)") from None
        os.replace(tmp, dest)  # only a readable checkpoint reaches the cache
    finally:
        Path(tmp).unlink(missing_ok=True)
    return dest, loaded


def _target(module) -> str:
    cls = type(module)
    return f"{cls.__module__}.{cls.__qualname__}"


def _load_ckpt(ckpt: str, map_location):
    """The checkpoint's model as :func:`src.models.place_model.load_place_model` rebuilds it, the local path
    and the checkpoint's dict (read once)."""
    from src.models.place_model import _check_map_location, load_place_model
    from src.utils.errors import DataError
    from src.utils.validate import load_checkpoint

    device = _check_map_location(map_location)  # before any download: one line for a missing device
    path, loaded = _resolve_ckpt(ckpt)  # the file's dict, read once for load_place_model and _ckpt_backbone
    if loaded is not None and device is None:  # map_location a dict / callable: torch.load applies it
        loaded = None
    if loaded is None and path.is_file():
        try:
            loaded = load_checkpoint(path, map_location="cpu" if device is not None else map_location)
        except DataError:  # a pickled type the weights-only load refuses: its own line
            raise
        except Exception:  # noqa: BLE001 - unreadable: load_place_model names the problem
            pass
    try:
        model = load_place_model(path, map_location=map_location, loaded=loaded)
    except DataError as exc:
        if _is_pretrain(path):  # readable, but the scene-classification backbone without a NetVLAD head
            raise DataError(path, "a scene-pretraining checkpoint (task=pretrain): a backbone without the "
                                  "place-recognition head; give a fine-tuning checkpoint (python -m src.train)") \
                from None
        if _is_url(ckpt):  # the cached download of an older run of this code, or a changed file
            raise DataError(None, f"{exc}; it is the cached download of {ckpt}: delete {path} to "
                                  "re-download it") from None
        raise
    return model, path, loaded


def _load(name: str, ckpt: str | None, pretrained: bool, map_location):
    from omegaconf import OmegaConf

    from src.models.place_model import _check_map_location, build_place_model, without_weights
    from src.utils.errors import DataError

    bcfg = OmegaConf.to_container(OmegaConf.load(_ROOT / "conf" / "backbone" / f"{name}.yaml"), resolve=True)
    acfg = OmegaConf.to_container(OmegaConf.load(_ROOT / "conf" / "aggregator" / "netvlad.yaml"), resolve=True)
    if ckpt is not None:
        model, path, loaded = _load_ckpt(ckpt, map_location)
        target = _target(model.backbone)
        if target != bcfg["_target_"]:
            got = _ckpt_backbone(loaded, target)
            if got in _ENTRY_BACKBONES:
                raise DataError(path, f"holds a {got} model, not {name} (use the {got}_netvlad entry point)")
            raise DataError(path, f"holds a {got} model, not {name} (load it with the place_model entry point)")
        agg = _target(model.aggregator)
        if agg != acfg["_target_"]:  # the entry point promises NetVLAD descriptors
            raise DataError(path, f"holds a {name} model with the {type(model.aggregator).__name__} aggregator "
                                  f"({agg}), not NetVLAD (load it with the place_model entry point)")
        return model.eval()
    device = _check_map_location(map_location)
    bcfg = without_weights(bcfg, pretrained=bool(pretrained))
    if pretrained and "pretrained" not in bcfg:
        raise DataError(None, f"pretrained=True: backbone {name} ({bcfg['_target_']}) has no pretrained option")
    model = build_place_model(bcfg, acfg)
    return (model.to(device) if device is not None else model).eval()


def _is_pretrain(path: Path) -> bool:
    """Whether ``path`` is a scene-pretraining checkpoint: the Lightning checkpoint of ``task=pretrain``
    (``hyper_parameters.backbone_cfg``) or the ``backbone.pt`` it exports (``backbone_cfg`` + ``state_dict``)."""
    from src.utils.errors import DataError
    from src.utils.validate import checkpoint_info

    try:
        info = checkpoint_info(path, key="ckpt")
    except DataError:  # not readable: load_place_model's own message says so
        return False
    return info["kind"] == "pretrain" or (info["kind"] == "plain" and "backbone_cfg" in info["ckpt"])


def _ckpt_backbone(ckpt: dict, target: str) -> str:
    """The checkpoint's backbone as an entry-point name: its optional ``name`` label, else the
    conf/backbone/<name>.yaml whose ``_target_`` is the loaded backbone class ``target``, else ``target``.
    ``ckpt``: the checkpoint's dict as :func:`_load` read it (and load_place_model vetted it)."""
    from omegaconf import OmegaConf

    backbone = ckpt["hyper_parameters"]["model_cfg"]["backbone"]
    label = backbone.get("name") if hasattr(backbone, "get") else None
    if label:
        return str(label)
    for name in _ENTRY_BACKBONES:
        if OmegaConf.load(_ROOT / "conf" / "backbone" / f"{name}.yaml").get("_target_") == target:
            return name
    return target


def place_model(ckpt: str | None = None, map_location="cpu"):
    """The place model a checkpoint of ``python -m src.train`` holds, whatever its backbone (any of
    conf/backbone/, a new one included) and aggregator (any of conf/aggregator/: NetVLAD, GeM, ...);
    ``(B, 3, H, W)`` ImageNet-normalised images -> ``(B, D)`` L2-normalised descriptors, ``D`` the model's
    ``descriptor_dim``. ``ckpt`` (a path or an http(s) URL) is required."""
    from src.utils.errors import DataError

    if ckpt is None:
        raise DataError(None, "place_model: give ckpt=PATH_OR_URL (a checkpoint of python -m src.train); for a "
                              "model with random weights use a <name>_netvlad entry point")
    model, _, _ = _load_ckpt(ckpt, map_location)
    return model.eval()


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
